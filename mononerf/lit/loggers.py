"""``ResumableCSVLogger``: Lightning's CSV logger, appending to ``metrics.csv`` on resume.

Lightning's writer deletes an existing ``metrics.csv`` when it starts; a run resumed with
``ckpt_path=last`` would lose the curves logged before the interruption. Rows logged after the
checkpoint a run resumes from are replaced by the resumed run's.
"""

import csv

from lightning.pytorch.loggers import CSVLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.loggers.logger import rank_zero_experiment


class AppendingExperimentWriter(ExperimentWriter):
    """Keeps an existing ``metrics.csv`` and its columns; new rows are appended. Rows of the
    interrupted run at or after the first step this one logs (written after the checkpoint it
    resumes from, so logged again now) are dropped first: every step has its rows once."""

    def _check_log_dir_exists(self) -> None:
        self._earlier_rows = self._fs.isfile(self.metrics_file_path)
        if not self._earlier_rows:
            return
        with self._fs.open(self.metrics_file_path, "r", newline="") as f:
            self.metrics_keys = sorted(next(csv.reader(f), []))

    def log_metrics(self, metrics_dict: dict, step: int | None = None) -> None:
        if self._earlier_rows and step is not None:
            self._drop_rows_from(step)
            self._earlier_rows = False
        super().log_metrics(metrics_dict, step)

    def _drop_rows_from(self, step: int) -> None:
        with self._fs.open(self.metrics_file_path, "r", newline="") as f:
            rows = list(csv.DictReader(f))
        kept = [row for row in rows if not row.get("step") or int(float(row["step"])) < step]
        if len(kept) < len(rows):
            with self._fs.open(self.metrics_file_path, "w", newline="") as f:
                writer = csv.DictWriter(f, fieldnames=self.metrics_keys)
                writer.writeheader()
                writer.writerows(kept)


class ResumableCSVLogger(CSVLogger):
    """``CSVLogger`` whose writer appends (use a fixed ``version`` so a resumed run finds its file)."""

    @property
    @rank_zero_experiment
    def experiment(self) -> AppendingExperimentWriter:
        if self._experiment is None:
            self._fs.makedirs(self.root_dir, exist_ok=True)
            self._experiment = AppendingExperimentWriter(log_dir=self.log_dir)
        return self._experiment
