"""What a design found (:class:`SeparationResult`), the record the outputs are written from."""
from __future__ import annotations

import dataclasses
from pathlib import Path

from .maths import Approach
from .schema import Channel


@dataclasses.dataclass
class SeparationResult:
    """What :func:`design` found. Units: the scenes' (L, T, F); ``*_over_d`` in channel half-widths.

    ``populations`` (A, B); ``channel``; ``d`` [L]; ``map`` list of dicts per u0 (``u0``,
    ``x_eq_over_d`` (2,), ``how`` (2,), ``n_stable`` (2,), ``separation``, ``stage``); ``samples``
    list of dicts (population index, u0, x_over_d (measured mean), vm, vm_se, vy_rel, status);
    ``best_u0``, ``separation`` (S at best_u0), ``x_eq_over_d`` (2,), ``x_eq_se_over_d`` (2,),
    ``how`` (2,); ``robust`` (dict: u0_minus, u0_plus, S_minus, S_plus, dS_dlnu0, loss, window);
    ``approach`` (:class:`Approach`); ``verify`` list of dicts (one per trajectory); ``n_runs``
    (executed), ``n_reused`` (found finished in the output directory), ``wall_seconds``, ``output_dir``, ``paths``;
    ``lbm`` list of dicts (one per population: the LBM confirmation,
    :func:`validation.studies.separate.confirm.confirm_lbm`; empty without ``confirm_lbm``)."""
    populations: tuple
    channel: Channel
    d: float
    map: list
    samples: list
    best_u0: float
    separation: float
    x_eq_over_d: tuple
    x_eq_se_over_d: tuple
    how: tuple
    robust: dict
    approach: Approach | None
    verify: list
    n_runs: int
    wall_seconds: float
    output_dir: Path
    paths: dict = dataclasses.field(default_factory=dict)
    device: str = "cpu"
    n_reused: int = 0
    lbm: list = dataclasses.field(default_factory=list)


