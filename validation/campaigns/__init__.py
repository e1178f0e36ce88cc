"""Campaigns: one TOML file sweeps scene keys into many runs, executes them with a pluggable
measurement function, resumes after an interruption, and collects one results table
(format: ``docs/campaigns.md``).

- :mod:`.spec`: :func:`load_campaign` validates the file (every problem at once,
  :class:`CampaignError`); :meth:`Campaign.expand` builds and validates one :class:`RunSpec` per
  (variant, sweep point) before anything runs.
- :mod:`.executors`: :func:`execute_run` and the executors (:data:`EXECUTORS`).
- :mod:`.tables`: the results table (``campaign.csv``, ``campaign.h5``).
- :mod:`.run`: :func:`run_campaign` runs what has no usable ``result.json`` yet (none, or a damaged
  one: :func:`result_problem`) and writes the table.
- :mod:`.cli`: ``lbib campaign`` and ``python -m validation.campaigns``.

Override order, for every run: base scene -> campaign profile (by device kind) -> variant overrides
-> variant profile -> sweep point; derived keys (:data:`DERIVED_KEYS`) of any layer are applied
after every plain key, in that same layer order, so they see the final domain.

Measurement contract: ``measure(scene: dict, run_dir: pathlib.Path, device: str) -> dict`` of flat
scalars (str, int, float, bool); a measure that takes the keyword ``overrides`` also gets the run's
:attr:`RunSpec.overrides` (to store with its outputs). Optionally, in the same module,
``estimate(scene: dict, device: str) -> float`` seconds and ``UNITS``, a dict of result field ->
unit (:mod:`validation.running.units`) that the table states.

Neither Warp, h5py nor the scene schema is imported at module import time: worker processes only
import what the measure needs (``device="auto"`` imports Warp when it is resolved).
"""
from .cli import add_cli, main
from .executors import (EXECUTORS, GPU_WORKERS, RESULT_FILE, DaskExecutor, Executor, LocalExecutor,
                        ProcessExecutor, default_executor, execute_run, in_process, read_result, result_problem)
from .lock import LOCK_FILE, OutputFolderInUse, output_folder_lock
from .run import CampaignInterrupted, CampaignResult, device_name, report_campaign, run_campaign
from .spec import (DERIVED_KEYS, DERIVED_UNITS, DEVICE_KINDS, MAX_LABEL_IN_PATH, NAME_PATTERN, Campaign, CampaignError,
                   ExecutorUnavailable, RunSpec, Variant, canonical_json, device_kind, load_campaign,
                   pydantic_problems, campaign_device, set_path)
from .tables import (LEADING_COLUMNS, RESERVED_FIELDS, TRAILING_COLUMNS, build_table, column_units, load_table,
                     load_units, write_records)

__all__ = [
    "Campaign", "CampaignError", "CampaignInterrupted", "CampaignResult", "DERIVED_KEYS", "DERIVED_UNITS", "DEVICE_KINDS", "DaskExecutor", "EXECUTORS",
    "Executor", "ExecutorUnavailable", "GPU_WORKERS", "LEADING_COLUMNS", "LocalExecutor", "MAX_LABEL_IN_PATH",
    "NAME_PATTERN", "ProcessExecutor", "RESERVED_FIELDS", "RESULT_FILE", "RunSpec", "TRAILING_COLUMNS",
    "Variant", "add_cli", "build_table", "canonical_json", "column_units", "load_units", "default_executor", "device_kind", "in_process", "device_name",
    "execute_run", "LOCK_FILE", "OutputFolderInUse", "output_folder_lock", "load_campaign", "load_table", "main", "pydantic_problems", "read_result", "campaign_device", "result_problem",
    "report_campaign", "run_campaign", "set_path", "write_records",
]
