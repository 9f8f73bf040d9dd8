"""argparse types shared by the command lines (data converter, synthetic generator, benchmark)."""

import argparse


def count(minimum: int):
    """argparse type: a whole number of at least ``minimum`` (argparse then prints the usage and
    ``argument --flag: must be ...`` and exits with status 2)."""
    def parse(text: str) -> int:
        if not text.isdigit() or int(text) < minimum:
            raise argparse.ArgumentTypeError(f"must be a whole number of at least {minimum}, got {text!r}")
        return int(text)
    return parse
