"""Launchers of the fluid's kernels: the argument list of the stream-collide kernel, built once.

Each launcher returns at once for an empty lattice and passes ``device=`` explicitly. The
stream-collide launches take their launch configuration (threads per block, launch bounds, the lean
or grid-stride form, the grid cap, the node order, the kernel form with the grid-dependency wait)
from one :class:`lbib.launch.LaunchConfig`; the kernel's 25 arguments come from
:func:`stream_collide_inputs` for the plain and the immersed-boundary launches alike.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..box import BBOX_SIZE, BOXINFO_SIZE, bbox_slots
from ..launch import LaunchConfig, check_max_blocks, check_sweep
from .indexing import division_factor
from .kernels import init_kernel, macroscopic_kernel, stream_collide_kernel
from .model import FluidModel, FluidState
from .region import IBM_BOX, IBM_BOX_INTERIOR, IBM_NONE, IBM_PARTS, PART_ALL, PART_BULK, PART_REGION


def _empty(model: FluidModel, dtype) -> wp.array:
    # placeholder for an argument a kernel variant never reads (kept per model and dtype: no
    # per-step allocation)
    cache = model.__dict__.setdefault("_empties", {})
    if dtype not in cache:
        cache[dtype] = wp.empty(0, dtype=dtype, device=model.device)
    return cache[dtype]


def ensure_macro_arrays(model: FluidModel, state: FluidState) -> None:
    """Allocate ``state.rho`` ((ncell,) model dtype) and ``state.u`` ((ncell,) vec3) where None."""
    if state.rho is None:
        state.rho = wp.empty(model.ncell, dtype=model.dtype, device=model.device)
    if state.u is None:
        state.u = wp.empty(model.ncell, dtype=model.vec3, device=model.device)


def sweep_reverse(sweep: str, state_in: FluidState, state_out: FluidState) -> int:
    """The ``reverse`` argument (0 or 1) of the stream-collide launch ``state_in -> state_out``
    for the node order ``sweep`` (one of :data:`lbib.launch.SWEEPS`): 1 iff ``sweep == "alternate"``
    and ``state_in.f`` lies at the higher device address, so that the two directions of a ping-pong
    pair differ whatever order the states were made in. Raises ValueError for an unknown ``sweep``."""
    return int(check_sweep(sweep) == "alternate" and state_in.f.ptr > state_out.f.ptr)


def stream_collide_inputs(model: FluidModel, state_in: FluidState, state_out: FluidState, reverse: int, *,
                          force: wp.array | None = None, rho_out: wp.array | None = None,
                          u_out: wp.array | None = None, box_force: wp.array | None = None,
                          flags: wp.array | None = None, count: wp.array | None = None,
                          boxinfo: wp.array | None = None, box=(0, 0, 0), interior=None,
                          counter=(0.0, 0.0, 0.0), bbox: wp.array | None = None) -> list:
    """The arguments of :func:`lbib.fluid.kernels.stream_collide_kernel`, in its order: the
    populations ``state_in.f`` -> ``state_out.f``, the lattice sizes and their division factors, the
    model's relaxation rates, body force g and wall momenta rho0 u_w, then the optional arrays and
    values (None: a zero-length placeholder the kernel variant never reads).

    Args:
        reverse: 1 to sweep from the last node down (:func:`sweep_reverse`), else 0.
        force: the dense (ncell,) vec3 force field the step reads (plain launch with a force field)
            or writes (IBM modes).
        rho_out, u_out: (ncell,) rho and vec3 u written by a launch with ``write_macro``; in the IBM
            modes ``u_out`` is the box-local u.
        box_force, flags, count, boxinfo, box, interior, counter, bbox: the IBM modes' box-local
            force, inside flags and their count, box origins, box size (3 ints), total interior force
            (3 floats or None), uniform counter force (3 floats) and the input state's integer
            bounding box (see :func:`record_ibm_stream_collide`).
    """
    T = model.dtype
    vec = _empty(model, model.vec3)
    ei = _empty(model, wp.int32)
    return [
        state_in.f,
        state_out.f,
        vec if force is None else force,
        _empty(model, T) if rho_out is None else rho_out,
        vec if u_out is None else u_out,
        model.nx,
        model.ny,
        model.nz,
        wp.float64(division_factor(model.nz)),
        wp.float64(division_factor(model.ny)),
        wp.float64(division_factor(model.nx)),
        T(model.omega_plus),
        T(model.omega_minus),
        model.vec3(*model.body_force),
        T(model.rho0 * model.wall_velocity[0]),  # the kernel takes the wall momentum rho_w u_w
        T(model.rho0 * model.wall_velocity[1]),
        vec if box_force is None else box_force,
        ei if flags is None else flags,
        ei if count is None else count,
        _empty(model, wp.vec4i) if boxinfo is None else boxinfo,
        wp.vec3i(*box),
        wp.vec3d(*(interior if interior is not None else (0.0, 0.0, 0.0))),
        model.vec3(*[float(v) for v in counter]),
        int(reverse),
        ei if bbox is None else bbox,
    ]


def _launch_stream_collide(model: FluidModel, kernel, dim: int, inputs: list, launch: LaunchConfig,
                           record_cmd: bool):
    return wp.launch(kernel, dim=dim, inputs=inputs, device=model.device, record_cmd=record_cmd,
                     block_dim=launch.block_dim, max_blocks=check_max_blocks(launch.max_blocks, launch.lean))


def _launch_bounds(launch: LaunchConfig):
    return None if not launch.min_blocks else (int(launch.block_dim), int(launch.min_blocks))


def _static_shape(model: FluidModel, launch: LaunchConfig):
    # the lattice's sizes for a kernel built for them (LaunchConfig.static_shape; native storage only)
    if launch.static_shape and model.storage == "native":
        return (model.nx, model.ny, model.nz)
    return None


def _config(model: FluidModel, launch: LaunchConfig | None) -> LaunchConfig:
    if launch is None:
        return LaunchConfig.for_device(model.device)
    if not isinstance(launch, LaunchConfig):
        raise ValueError(f"launch must be a lbib.launch.LaunchConfig or None, got launch={launch!r}")
    return launch.resolved(model.device)


def eval_stream_collide(model: FluidModel, state_in: FluidState, state_out: FluidState, write_macro: bool = False,
                        record_cmd: bool = False, launch: LaunchConfig | None = None):
    """One fused pull stream-collide step from ``state_in.f`` to ``state_out.f`` (and, with
    ``write_macro``, rho and u of the collided populations into ``state_out.rho``/``state_out.u``).

    With ``record_cmd`` nothing runs and the recorded ``wp.Launch`` is returned for fast replay
    (the generic-overload resolution of ``wp.launch`` costs far more than a small lattice step;
    the recorded launch keeps ``max_blocks``). ``launch``: the launch configuration
    (:class:`lbib.launch.LaunchConfig`; its fluid knobs, ``pdl`` selecting the kernel form that may
    run behind a programmatic graph edge); None: :meth:`LaunchConfig.for_device` of the model's
    device, :class:`lbib.fluid.FluidSolver`'s default."""
    launch = _config(model, launch)
    rev = sweep_reverse(launch.sweep, state_in, state_out)
    if model.ncell == 0:
        return None
    kernel = stream_collide_kernel(model.collision, model.walls, model.forcing, model.force_field, bool(write_macro),
                                   IBM_NONE, _launch_bounds(launch), launch.lean, model.storage, PART_ALL,
                                   launch.pdl, shape=_static_shape(model, launch), access=model.access)
    rho_out = u_out = None
    if write_macro:
        ensure_macro_arrays(model, state_out)
        rho_out, u_out = state_out.rho, state_out.u
    inputs = stream_collide_inputs(model, state_in, state_out, rev, rho_out=rho_out, u_out=u_out,
                                   force=state_in.force if model.force_field else None)
    return _launch_stream_collide(model, kernel, model.ncell, inputs, launch, record_cmd)


def record_ibm_stream_collide(
    model: FluidModel,
    state_in: FluidState,
    state_out: FluidState,
    box_force: wp.array,
    u_box: wp.array,
    boxinfo: wp.array,
    box: tuple[int, int, int],
    counter=(0.0, 0.0, 0.0),
    interior=None,
    flags: wp.array | None = None,
    count: wp.array | None = None,
    part: str = "all",
    bbox: wp.array | None = None,
    launch: LaunchConfig | None = None,
    boxes: int = 1,
):
    """The recorded (``wp.Launch``) immersed-boundary stream-collide step (see
    :func:`lbib.fluid.kernels.stream_collide_kernel`, ``ibm`` modes): force from the particle's box,
    the dense field ``state_in.force`` written with the force this step uses, u into the box-local
    ``u_box``; with ``boxes`` > 1 particle boxes, the sum of their forces and u into each.

    Args:
        box_force, u_box: box-local (boxes*bx*by*bz,) vec3 arrays of the model precision, box m's
            node ``(ii, jj, kk)`` at ``m bx by bz + (jj * bz + kk) * bx + ii``.
        boxinfo: vec4i device array, :data:`lbib.box.BOXINFO_SIZE` entries per box (box m's origin at
            ``[5 m]``, its previous origin and valid flag at ``[5 m + 1]``; see :mod:`lbib.ibm.fused`).
        box: (bx, by, bz), the size of every box.
        counter: uniform force density added everywhere (3 floats).
        interior: total interior force (3 floats) spread as interior / count over the nodes with
            ``flags == 1``, or None.
        part: "all" (every node, one thread each), "bulk" (the nodes outside the particles' regions)
            or "region" (the regions' nodes: ``boxes * prod(min(B_a + 2, n_a))`` threads, the
            largest region per box, of which those beyond this step's region or at a node owned by a
            lower-index region return); see :data:`IBM_PARTS`.
        bbox: for "bulk" and "region", the input state's integer bounding boxes (int32
            ``(6 bbox_slots(boxes),)`` device array, :func:`lbib.box.bbox_slots`: with several
            particles their union last; :attr:`lbib.coupled.IBMState.bbox`), which fix the regions.
        launch: this launch's configuration (:class:`lbib.launch.LaunchConfig`: its fluid knobs, with
            ``pdl`` selecting the kernel form that may run behind a programmatic graph edge and, for
            the bulk, ``bulk_early_exit`` the form that returns at a region's node before its pull;
            the coupled step passes :meth:`LaunchConfig.coupled_fluid_launch`); None:
            :meth:`LaunchConfig.for_device` of the model's device.
        boxes: the number of particle boxes (an int >= 1).
    """
    if not model.force_field:
        raise ValueError("record_ibm_stream_collide: the model has no force field")
    if part not in IBM_PARTS:
        raise ValueError(f"record_ibm_stream_collide: part must be one of {IBM_PARTS}, got part={part!r}")
    if isinstance(boxes, bool) or not isinstance(boxes, (int, np.integer)) or boxes < 1:
        raise ValueError(f"record_ibm_stream_collide: boxes must be an int >= 1, got boxes={boxes!r}")
    boxes = int(boxes)
    ip = IBM_PARTS.index(part)
    size = BBOX_SIZE * bbox_slots(boxes)
    if ip != PART_ALL and (bbox is None or bbox.shape != (size,) or bbox.dtype != wp.int32):
        raise ValueError(f"record_ibm_stream_collide: part={part!r} needs the state's ({size},) int32 bbox, "
                         f"got {bbox!r}")
    nb = int(np.prod(box))
    for name, arr in (("box_force", box_force), ("u_box", u_box)):
        if arr.shape != (boxes * nb,):
            raise ValueError(f"record_ibm_stream_collide: {name} must have shape ({boxes * nb},) for {boxes} "
                             f"box(es) of {tuple(box)}, got {arr.shape}")
    if boxinfo.shape[0] < BOXINFO_SIZE * (boxes - 1) + 2:  # the kernel reads [5 m] and [5 m + 1]
        raise ValueError(f"record_ibm_stream_collide: boxinfo of shape {boxinfo.shape} is too short for "
                         f"{boxes} box(es)")
    launch = _config(model, launch)
    rev = 0 if ip == PART_REGION else sweep_reverse(launch.sweep, state_in, state_out)
    mode = IBM_BOX if interior is None else IBM_BOX_INTERIOR
    kernel = stream_collide_kernel(model.collision, model.walls, model.forcing, model.force_field, False, mode,
                                   _launch_bounds(launch), launch.lean, model.storage, ip, launch.pdl, boxes,
                                   ip == PART_BULK and launch.bulk_early_exit, _static_shape(model, launch),
                                   access=model.access)
    dim = model.ncell
    if ip == PART_REGION:
        dim = boxes * int(np.prod([min(b + 2, n) for b, n in zip(box, (model.nx, model.ny, model.nz))]))
    inputs = stream_collide_inputs(model, state_in, state_out, rev, force=state_in.force, u_out=u_box,
                                   box_force=box_force, flags=flags, count=count, boxinfo=boxinfo, box=box,
                                   interior=interior, counter=counter, bbox=bbox)
    return _launch_stream_collide(model, kernel, dim, inputs, launch, True)


def eval_macroscopic(model: FluidModel, state: FluidState) -> None:
    """Fill ``state.rho`` and ``state.u`` (allocated if None) from ``state.f`` and the force
    (g + ``state.force``) that produced it: rho = sum f, u = (sum c f* - F/2)/rho."""
    if model.ncell == 0:
        return
    ensure_macro_arrays(model, state)
    kernel = macroscopic_kernel(model.forcing, model.storage, model.access)
    force = state.force if model.force_field else _empty(model, model.vec3)
    wp.launch(
        kernel,
        dim=model.ncell,
        inputs=[state.f, force, model.vec3(*model.body_force), state.rho, state.u],
        device=model.device,
    )


def eval_init_equilibrium(model: FluidModel, state: FluidState, rho: wp.array, u: wp.array) -> None:
    """Set ``state.f`` to the post-collision populations of equilibrium at (rho, u) under the
    current force; rho: (ncell,) model dtype, u: (ncell,) vec3."""
    if model.ncell == 0:
        return
    kernel = init_kernel(model.force_field, model.storage, model.access)
    force = state.force if model.force_field else _empty(model, model.vec3)
    wp.launch(
        kernel,
        dim=model.ncell,
        inputs=[rho, u, force, model.vec3(*model.body_force), state.f],
        device=model.device,
    )
