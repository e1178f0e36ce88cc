"""Run-time watchdog of the lattice: one device reduction over the populations (and the IBM box).

:func:`eval_fluid_watch` launches one grid-stride kernel over the cells of a
:class:`lbib.fluid.FluidState` that reads the 19 post-collision populations of each cell once and
reduces, into columns of a watch array (``(S, M)`` float64, the layout of
:mod:`bead_model.watch`: slot ``t % S`` per thread, the host reduces the slots after its
one copy), see :data:`FLUID_COLUMNS`:

- ``nonfinite_cells`` (sum): cells whose density or momentum is NaN or infinite (a NaN or an
  infinity in any population propagates into them);
- ``speed2_max`` (max): the largest ``|u|^2`` of the finite cells, ``u = (sum_q c_q f*_q - F/2) / rho``
  with ``F = g + force`` (the half-force corrected velocity of :meth:`FluidSolver.macroscopic`)
  [(dx/dt)^2];
- ``box_overflow`` (max): the fused IBM's sticky overflow flag (``1``: a particle outgrew its
  marking/force box in some step since the solver was built; ``2``: with ``overlap=True`` an end of
  a particle's bounding box moved more than one node in a step), 0 without a box;
- ``box_excess`` (max): for the current positions, ``max_a (extent_a - allowed_a)`` in nodes of the
  integer bounding box (the state's ``bbox``) against the box (``B_a - 2 MARGIN``, or ``n_a`` when
  the box spans the axis), the largest over the particles (one box each, ``bbox`` holding 6 entries
  per particle): > 0 means the next step's box cannot hold that particle; -1e300 without;
- ``density_shift_sum`` (sum): ``sum_cells (rho - 1)`` over all cells (NaN when any cell is), each
  cell's 19 stored values summed in float64, so that ``ncell + density_shift_sum`` is the total mass
  to float64 round-off: what :func:`total_mass` (:meth:`lbib.fluid.FluidSolver.total_mass`) reads
  instead of copying the lattice to the host (that copy cost ~0.15 s per record at 120 x 100 x 100
  on an H100).

The kernel is generic over the arithmetic dtype (float32/float64), loads the populations through the
model's storage format (:mod:`lbib.storage`: native, or float16, where a NaN stays a NaN and an
overflow is stored as an infinity), accumulates in float64, and is built per static configuration
(forcing, storage; the force field is read when one is passed). Lattice units.

The module reads a fluid state through its model's attributes and imports neither :mod:`lbib.fluid`
nor the immersed boundary (:mod:`lbib.ibm`, :mod:`lbib.coupled`): the fluid solver's
:meth:`~lbib.fluid.FluidSolver.total_mass` delegates to :func:`total_mass` (pyproject.toml's
import-linter contracts keep it so).
"""
from __future__ import annotations

import functools
from typing import Any

import warp as wp

from bead_model.particles.watchdog import eval_particle_watch
from bead_model.watch import MAX, SUM, reduce_watch, watch_init, watch_threads

from .box import BBOX_SIZE, MARGIN, bbox_particles
from .lattice import density_shift, half_force_momentum, momentum
from .storage import get_storage

FLUID_COLUMNS = (("nonfinite_cells", SUM), ("speed2_max", MAX), ("box_overflow", MAX), ("box_excess", MAX),
                 ("density_shift_sum", SUM))
"""(name, reduction) of the columns :func:`eval_fluid_watch` writes, in order."""


@functools.lru_cache(maxsize=None)
def _fluid_watch_kernel(forcing: bool, storage: str, access: tuple):
    load = get_storage(storage).accessors(*access)[0]

    def fluid_watch(f: wp.array2d(dtype=Any), force: wp.array(dtype=Any), g: Any, ncell: int, nthreads: int,
                    bbox: wp.array(dtype=wp.int32), overflow: wp.array(dtype=wp.int32), box: wp.vec3i,
                    n: wp.vec3i, values: wp.array2d(dtype=wp.float64), col: int):
        t = wp.tid()
        slot = t % values.shape[0]
        zero = wp.float64(0.0)
        bad = zero
        u2max = zero
        dsum = zero
        c = t
        while c < ncell:
            fl = wp.vector(length=19, dtype=type(g[0]))
            for q in range(wp.static(19)):
                fl[q] = wp.static(load)(f, q, c)
                dsum = dsum + wp.float64(fl[q])
            drho = density_shift(fl)
            mom = momentum(fl)
            if wp.static(forcing):
                mom = half_force_momentum(mom, g, force, c)
            m = wp.vec3d(mom)
            rho = wp.float64(1.0) + wp.float64(drho)
            if wp.isfinite(rho) and wp.isfinite(m):
                u2max = wp.max(u2max, wp.dot(m, m) / (rho * rho))
            else:
                bad = bad + wp.float64(1.0)
            c += nthreads
        if bad > zero:
            wp.atomic_add(values, slot, col + 0, bad)
        wp.atomic_max(values, slot, col + 1, u2max)
        wp.atomic_add(values, slot, col + 4, dsum)
        if t == 0:
            if overflow.shape[0] > 0:
                values[slot, col + 2] = wp.max(values[slot, col + 2], wp.float64(overflow[0]))
            if bbox.shape[0] >= BBOX_SIZE:
                worst = int(-(1 << 30))
                for pm in range(bbox_particles(bbox)):  # every particle against its box (not the union)
                    for a in range(3):
                        lim = box[a] - 2 * MARGIN
                        if box[a] >= n[a]:
                            lim = n[a]
                        o = BBOX_SIZE * pm + a
                        worst = wp.max(worst, bbox[o + 3] - bbox[o] + 1 - lim)
                values[slot, col + 3] = wp.max(values[slot, col + 3], wp.float64(worst))

    return wp.kernel(fluid_watch, enable_backward=False, module="unique", name="fluid_watch")


def eval_fluid_watch(model, state, values: wp.array, col: int, bbox: wp.array | None = None,
                     overflow: wp.array | None = None, box=None) -> None:
    """Reduce the watch quantities of ``state`` (a :class:`lbib.fluid.FluidState` of ``model``) into
    columns ``col .. col + 4`` of ``values`` (``(S, M)`` float64 on the model's device, initialised
    by :func:`bead_model.watch.watch_init`). With IBM boxes, ``bbox`` is the particle
    state's ``(6 P,)`` int32 bounding boxes (one per particle), ``overflow`` the solver's ``(1,)``
    int32 flag and ``box`` the size ``(B_x, B_y, B_z)`` of every box; ``overflow`` alone (the
    unfused interior marker) sets the flag column only. One launch, no host read; returns at once without cells."""
    if model.ncell == 0:
        return
    d = model.device
    n = watch_threads(model.ncell, d)
    empty = wp.zeros(0, dtype=wp.int32, device=d)
    force = state.force if model.force_field else wp.zeros(0, dtype=model.vec3, device=d)
    wp.launch(_fluid_watch_kernel(model.forcing, model.storage, model.access), dim=n,
              inputs=[state.f, force, model.vec3(*model.body_force), model.ncell, n,
                      bbox if bbox is not None and box is not None else empty,
                      overflow if overflow is not None else empty,
                      wp.vec3i(*(box if box is not None else (0, 0, 0))),
                      wp.vec3i(model.nx, model.ny, model.nz), values, int(col)], device=d)


def total_mass(model, state) -> float:
    """Total mass sum over nodes of rho of ``state`` (a :class:`lbib.fluid.FluidState` of ``model``,
    lattice units), float64: one :func:`eval_fluid_watch` launch (its ``density_shift_sum``, each
    cell's 19 stored values f_q - w_q summed in float64) and a copy of (32, 5) float64 — not the
    lattice, whose copy and host sum cost ~0.15 s at 120 x 100 x 100 and were most of a campaign
    run's time when recorded every 250 steps."""
    values = wp.array(watch_init(FLUID_COLUMNS), dtype=wp.float64, device=model.device)
    eval_fluid_watch(model, state, values, 0)
    return float(model.ncell + reduce_watch(values.numpy(), FLUID_COLUMNS)["density_shift_sum"])


def ibm_watch_arrays(ibm, state) -> dict:
    """The keyword arguments of :func:`eval_fluid_watch` for the box of an
    :class:`lbib.coupled.IBMSolver` and its state ``state``: the fused step's box, the state's
    bounding box and the overflow flag; the interior marker's flag (unfused); nothing otherwise."""
    fused = getattr(ibm, "_fused", None)
    if fused is not None:
        return {"bbox": fused.bbox(state), "overflow": fused.overflow, "box": fused.box}
    if ibm.marker is not None:
        return {"overflow": ibm.marker.overflow}
    return {}


def eval_lbm_watch(model, fluid_state, values: wp.array, fluid_col: int, ibm=None, ibm_state=None,
                   particle_watch=None, particle_col: int | None = None, parts=None) -> None:
    """The device reductions of one watchdog check of a lattice with, optionally, an immersed
    particle: :func:`eval_fluid_watch` of ``fluid_state`` into columns ``fluid_col ..`` (with the
    particle's box when ``ibm`` is an :class:`lbib.coupled.IBMSolver`), then
    :func:`bead_model.particles.watchdog.eval_particle_watch` of ``ibm_state.positions`` (with
    ``particle_watch``, a ``ParticleWatchModel``) into columns ``particle_col ..``. ``values`` is the
    ``(S, M)`` float64 watch array, initialised by the caller. Two launches at most, no host read:
    what :meth:`validation.running.sims.LBMSimulation.check` runs and ``lbib.bench_watchdog`` times.
    Several particles (``ibm`` on a group): ``parts``, one ``(ParticleWatchModel, vertex slice,
    column)`` per member, instead of ``particle_watch`` and ``particle_col`` (one launch more each)."""
    box = {} if ibm is None else ibm_watch_arrays(ibm, ibm_state)
    eval_fluid_watch(model, fluid_state, values, fluid_col, **box)
    if ibm is not None:
        for watch, vertices, col in parts if parts is not None else [(particle_watch, None, particle_col)]:
            x = ibm_state.positions if vertices is None else ibm_state.positions[vertices]
            eval_particle_watch(watch, x, values, col)
