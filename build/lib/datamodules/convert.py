"""``python -m datamodules.convert --from re10k|scannet --root <dataset> --to <shards>`` (see datamodules/shards.py)."""

from datamodules.shards import main

if __name__ == "__main__":
    main()
