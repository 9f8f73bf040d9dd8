"""Results tables and a plot of a sweep: ``python -m mononerf.report <sweep_dir>``.

Every folder under ``<sweep_dir>`` with a ``.hydra/overrides.yaml`` is a job. Writes
``report.md`` and ``report.csv`` (one row per job, columns = swept values, seed, headline metrics,
status; then the trivial baselines as their own rows) and ``report.png`` (each metric against the
first numeric swept key) into ``<sweep_dir>``. Failed and incomplete jobs are listed, not dropped.
"""

import argparse
import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import OmegaConf

from mononerf.evaluation.io import cell
from mononerf.run_config import RECORD_DIR
from mononerf.sweep import DONE, FAILED, results_path

# (task, metric, label) of the table columns, in the order of the paper's tables
METRICS = [
    ("nvs", "psnr", "PSNR ↑"),
    ("nvs", "ssim", "SSIM ↑"),
    ("nvs", "lpips", "LPIPS ↓"),
    ("depth", "abs_rel", "AbsRel ↓"),
    ("depth", "a1", "δ<1.25 ↑"),
    ("pose", "ate_rmse", "ATE ↓"),
    ("pose", "rpe_trans_dir_deg", "step direction ↓"),
]
BASELINES = (
    "`baseline`: copy of the source frame (NVS), constant depth (depth), zero motion (pose); "
    "`baseline (<name>)`: the other baselines stored in results.json (docs/evaluation.md)"
)


@dataclass
class Job:
    """One job folder of a sweep."""

    path: Path
    overrides: dict
    seed: object
    eval_tasks: list
    results: dict = field(default_factory=dict)  # task -> contents of results.json
    status: str = "done"  # done | failed | incomplete
    problems: list = field(default_factory=list)

    def metric(self, task: str, name: str, baseline: bool = False) -> Optional[float]:
        values = self.results.get(task, {})
        return (values.get("baseline", {}) if baseline else values).get(name)


def parse_overrides(lines: list) -> dict:
    """``key=value`` override strings → {key: value as written}."""
    parsed = OverridesParser.create().parse_overrides(lines)
    return {o.key_or_group: o.get_value_element_as_str() for o in parsed if not o.is_delete()}


def read_job(path: Path) -> Job:
    """Overrides, seed, evaluation results and status of the job folder ``path``."""
    overrides = parse_overrides(OmegaConf.to_container(OmegaConf.load(path / RECORD_DIR / "overrides.yaml")))
    config_file = path / RECORD_DIR / "config.yaml"
    config = OmegaConf.to_container(OmegaConf.load(config_file), resolve=False) if config_file.is_file() else {}
    tasks = list(config.get("eval_tasks") or [])
    job = Job(path, overrides, config.get("seed"), tasks)
    for task in sorted(set(tasks) | {p.parent.name for p in (path / "eval").glob("*/results.json")}):
        if results_path(path, task).is_file():
            job.results[task] = json.loads(results_path(path, task).read_text())
    if (path / FAILED).is_file():
        job.status = "failed"
        error = json.loads((path / FAILED).read_text()).get("error", "").strip().splitlines()
        job.problems.append(error[-1] if error else "failed")
    missing = [task for task in tasks if task not in job.results]
    if job.status != "failed" and (missing or not (path / DONE).is_file()):
        job.status = "incomplete"
        if not (path / DONE).is_file():
            job.problems.append(f"no {DONE}")
    if missing:
        job.problems.append("no results for " + ", ".join(missing))
    log_file = path / "train.log"
    if log_file.is_file():
        errors = [line.strip() for line in log_file.read_text(errors="replace").splitlines() if "][ERROR] - " in line]
        job.problems += [f"train.log: {line}" for line in errors[:3]]
    return job


def find_jobs(sweep_dir: Path) -> list:
    return [read_job(p.parent.parent) for p in sorted(Path(sweep_dir).rglob(f"{RECORD_DIR}/overrides.yaml"))]


def swept_keys(sweep_dir: Path, jobs: list) -> list:
    """The sweeper's parameters (``multirun.yaml``), then any other key whose value differs across jobs."""
    keys = []
    multirun = Path(sweep_dir) / "multirun.yaml"
    if multirun.is_file():
        sweeper = OmegaConf.to_container(OmegaConf.load(multirun)).get("hydra", {}).get("sweeper", {})
        keys = list(sweeper.get("params") or {})
    for job in jobs:
        for key in job.overrides:
            if key not in keys and len({j.overrides.get(key) for j in jobs}) > 1:
                keys.append(key)
    return keys


def _order(value) -> tuple:
    try:
        return (0, float(value), "")
    except (TypeError, ValueError):
        return (1, 0.0, str(value))


def _same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and math.isclose(a, b, rel_tol=1e-6))


def baseline_names(jobs: list, columns: list) -> list:
    """Baselines in the jobs' results: ``""`` (each task's trivial baseline, stored under the metric's
    own name) and every ``<name>_`` prefix of a stored ``<name>_<metric>`` (e.g. ``constant_velocity_``)."""
    names = [""]
    for job in jobs:
        for task, metric, _ in columns:
            for key in job.results.get(task, {}).get("baseline", {}):
                if key.endswith("_" + metric) and key[: -len(metric)] not in names:
                    names.append(key[: -len(metric)])
    return names


def _baseline_groups(jobs: list, columns: list, name: str) -> list:
    """[values, jobs] per distinct baseline; a job joins the first group it agrees with where both
    have values."""
    groups = []
    for job in jobs:
        values = [job.metric(t, name + m, baseline=True) for t, m, _ in columns]
        if all(v is None for v in values):
            continue
        for group in groups:
            if all(a is None or b is None or _same(a, b) for a, b in zip(group[0], values)):
                group[0] = [b if a is None else a for a, b in zip(group[0], values)]
                group[1].append(job)
                break
        else:
            groups.append([values, [job]])
    return groups


def build_rows(jobs: list, keys: list, columns: list) -> list:
    """Table rows (dicts): one per job in order of its swept values, then one per baseline and
    distinct value set (``row``: ``model``, ``baseline`` or ``baseline:<name>``).

    A baseline row shows a swept value only when the jobs it holds for share it (blank: all jobs)."""
    rows = []
    for job in sorted(jobs, key=lambda j: [_order(j.overrides.get(k)) for k in keys] + [str(j.path)]):
        row = {"row": "model", **{k: job.overrides.get(k) for k in keys}, "seed": job.seed, "status": job.status}
        row.update({f"{t}/{m}": job.metric(t, m) for t, m, _ in columns})
        row.update({"folder": job.path.name, "problems": "; ".join(job.problems)})
        rows.append(row)
    for name in baseline_names(jobs, columns):
        groups = _baseline_groups(jobs, columns, name)
        for values, members in groups:
            shared = {k: members[0].overrides.get(k) for k in keys}
            if len(groups) == 1:
                shared = dict.fromkeys(keys)
            shared = {k: v if all(j.overrides.get(k) == v for j in members) else None for k, v in shared.items()}
            row = {"row": f"baseline:{name[:-1]}" if name else "baseline", **shared, "seed": None, "status": None}
            row.update({f"{t}/{m}": v for (t, m, _), v in zip(columns, values)})
            rows.append({**row, "folder": None, "problems": None})
    return rows


def _label(row: dict) -> str:
    kind, _, name = row["row"].partition(":")
    label = {"model": "MonoNeRF", "baseline": "baseline"}[kind]
    return f"{label} ({name.replace('_', ' ')})" if name else label


def markdown(sweep_dir: Path, jobs: list, keys: list, columns: list, rows: list) -> str:
    counts = {s: sum(j.status == s for j in jobs) for s in ("done", "failed", "incomplete")}
    shared = jobs[0].overrides.items() if jobs else []
    fixed = sorted(f"`{k}={v}`" for k, v in shared if k not in keys and all(j.overrides.get(k) == v for j in jobs))
    header = ["", *keys, "seed", *[label for _, _, label in columns], "status"]
    lines = [
        f"# Sweep `{Path(sweep_dir).resolve().name}`",
        "",
        f"{len(jobs)} jobs in `{Path(sweep_dir).resolve()}`: " + ", ".join(f"{n} {s}" for s, n in counts.items()) + ".",
        "",
        f"Fixed overrides: {', '.join(fixed) or 'none'}.",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for row in rows:
        metrics = [row[f"{t}/{m}"] for t, m, _ in columns]
        cells = [_label(row), *[row[k] for k in keys], row["seed"], *metrics, row["status"]]
        lines.append("| " + " | ".join(cell(c, missing="") for c in cells) + " |")
    lines += ["", f"Baselines, on the same test samples: {BASELINES}. Blank swept values: all jobs.", ""]
    lines += ["## Failed or incomplete jobs", ""]
    unfinished = [j for j in jobs if j.status != "done" or j.problems]
    lines += [f"- `{j.path.name}`: {j.status}; {'; '.join(j.problems)}" for j in unfinished] or ["None."]
    return "\n".join(lines) + "\n"


def write_csv(path: Path, rows: list) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]) if rows else ["row"])
        writer.writeheader()
        writer.writerows(rows)


def plot(path: Path, keys: list, columns: list, rows: list) -> None:
    """One panel per metric: value against the first numeric swept key (else the first key), one
    line per combination of the other swept values, baselines dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    models = [r for r in rows if r["row"] == "model"]
    numeric = [k for k in keys if all(_order(r[k])[0] == 0 for r in models)]
    x_key = (numeric or keys or [None])[0]
    xs = [r[x_key] if x_key else r["folder"] for r in models]
    ticks = sorted(set(xs), key=_order)
    position = {x: float(x) if x_key in numeric else i for i, x in enumerate(ticks)}
    ncols = min(3, len(columns))
    nrows = math.ceil(len(columns) / ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.6 * ncols, 2.8 * nrows + 0.6), squeeze=False)
    for ax in axes.flat[len(columns) :]:
        ax.axis("off")
    for ax, (task, metric, label) in zip(axes.flat, columns):
        lines = {}
        for row, x in zip(models, xs):
            if isinstance(row[f"{task}/{metric}"], (int, float)):
                name = ", ".join(f"{k}={row[k]}" for k in keys if k != x_key) or "MonoNeRF"
                lines.setdefault(name, []).append((position[x], row[f"{task}/{metric}"]))
        for name, points in lines.items():
            ax.plot(*zip(*sorted(points)), marker="o", label=name)
        for row in rows:
            if row["row"] != "model" and isinstance(row[f"{task}/{metric}"], (int, float)):
                style = "--" if row["row"] == "baseline" else ":"
                ax.axhline(row[f"{task}/{metric}"], color="gray", linestyle=style, linewidth=1, label=_label(row))
        ax.set_xticks([position[x] for x in ticks], [str(x) for x in ticks])
        ax.set(title=label, xlabel=x_key or "job")
    unique = {}
    for ax in axes.flat:
        for handle, name in zip(*ax.get_legend_handles_labels()):
            unique.setdefault(name, handle)
    fig.legend(unique.values(), unique.keys(), loc="lower center", ncol=min(len(unique), 4), fontsize="small")
    fig.tight_layout(rect=(0, 0.6 / fig.get_figheight(), 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(sweep_dir: Path) -> dict:
    """Write ``report.md``, ``report.csv`` and (with any metric) ``report.png``; returns their paths
    and the jobs."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise FileNotFoundError(f"no such sweep folder: {sweep_dir}")
    jobs = find_jobs(sweep_dir)
    if not jobs and not (sweep_dir / "multirun.yaml").is_file():
        raise FileNotFoundError(f"{sweep_dir}: not a sweep folder (no multirun.yaml, no job folder with {RECORD_DIR}/overrides.yaml)")
    keys = swept_keys(sweep_dir, jobs)
    evaluated = {task for job in jobs for task in job.results}
    columns = [c for c in METRICS if c[0] in evaluated]
    rows = build_rows(jobs, keys, columns)
    out = {"md": sweep_dir / "report.md", "csv": sweep_dir / "report.csv", "jobs": jobs}
    out["md"].write_text(markdown(sweep_dir, jobs, keys, columns, rows))
    write_csv(out["csv"], rows)
    if columns:
        out["png"] = sweep_dir / "report.png"
        plot(out["png"], keys, columns, rows)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m mononerf.report", description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir", type=Path, help="folder of a multirun, e.g. outputs/train/multirun/planes")
    args = parser.parse_args(argv)
    try:
        report = write_report(args.sweep_dir)
    except FileNotFoundError as err:  # names the folder: one line, not a traceback
        raise SystemExit(f"error: {err}") from None
    print(report["md"].read_text(), end="")


if __name__ == "__main__":
    main()
