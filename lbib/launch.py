"""How the fluid step and the coupled (IBM) step are launched: one frozen :class:`LaunchConfig`.

Every knob here decides how the work of a step is spread over the device and scheduled, never what
it computes: on the CPU each gives bitwise the same populations, positions and force fields (Warp
runs a launch's threads in order there and ignores block sizes and grid caps); on a GPU the same up
to the float round-off of atomics (the coupled step) or of another compilation of the node update
(``lean``). The per-device defaults are chosen in one place, :meth:`LaunchConfig.for_device`;
``docs/performance.md`` has the measurements behind each default.

:class:`lbib.fluid.FluidSolver` reads the fluid knobs (``block_dim`` to ``graph_pairs``);
:class:`lbib.coupled.IBMSolver` reads all of them (for its own stream-collide launches the fluid
solver's, :data:`STREAM_COLLIDE_KNOBS`).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
import warp as wp

SWEEPS = ("alternate", "forward")
"""Orders in which a stream-collide launch visits the nodes (:attr:`LaunchConfig.sweep`).

"forward": thread t updates node t in every step. "alternate": of the two launches of a ping-pong
pair (A -> B and B -> A) the one that reads the array at the higher address runs backwards, so each
step starts at the end of the lattice the previous step finished with. The populations it wrote last
(a slice of the order of the GPU's L2 cache, 50 MB on an H100) are then read again before they are
evicted, which saves that many DRAM reads per step. It cannot change a result: every node's update
reads only the input array and writes only its own entries of the output array."""

BBOX_REDUCES = ("atomic", "block", "auto")
"""How the fused coupled step reduces each particle's integer bounding box
(:attr:`LaunchConfig.bbox_reduce`).

"atomic": every vertex adds its six bounds (min ceil and max floor per axis) with six integer
atomics into its particle's six entries. "block": the bounds are first reduced over each thread
block (one tile reduction of the six bounds per particle present in the block), then added with six
atomics per block and particle. "auto": "block" for several particles on CUDA, "atomic" otherwise
(:func:`bbox_reduce_for`). Integer min and max are exact and order-free: all give the same boxes on
every device."""


def bbox_reduce_for(bbox_reduce: str, several: bool, cuda: bool) -> str:
    """The form ``bbox_reduce`` (:data:`BBOX_REDUCES`) takes for a step of ``several`` particles
    (more than one) on a CUDA device (``cuda``) or the CPU: "auto" is "block" for several particles
    on CUDA (measured: the coupled step of ten 642-vertex capsules 0.93 x, 175 -> 163 us on an H200)
    and "atomic" for one particle (where the block form gained nothing for a cell of 2562 vertices
    and was slower for one capsule on an H100) and on the CPU (a thread block is one thread there);
    "atomic" and "block" are themselves. Returns "atomic" or "block"."""
    mode = check_bbox_reduce(bbox_reduce)
    if mode == "auto":
        return "block" if several and cuda else "atomic"
    return mode

MAX_BLOCKS_LIMIT = 2**31 - 1
"""Largest ``max_blocks`` (Warp passes it to its CUDA launcher as a C int)."""

STREAM_COLLIDE_KNOBS = ("block_dim", "min_blocks", "lean", "max_blocks", "sweep", "pdl")
"""The knobs of :class:`LaunchConfig` that shape the fluid's stream-collide launch: a coupled step
and its fluid solver must agree on them (:class:`lbib.coupled.IBMSolver` checks it)."""


def default_pdl(device) -> bool:
    """Whether programmatic dependent launch is on by default on ``device`` (:attr:`LaunchConfig.pdl`
    and ``chain_pdl``): on CUDA devices of compute capability 9.0 and newer, where it was measured
    faster (docs/performance.md); False on the CPU and on older GPUs."""
    dev = wp.get_device(device)
    return bool(dev.is_cuda and dev.arch >= 90)


def check_block_dim(block_dim, name: str = "block_dim") -> int:
    """Validate a CUDA block size (threads per block: a multiple of 32 in [32, 1024]) and return it;
    ``name``: the knob's name in the error message."""
    if isinstance(block_dim, bool) or not isinstance(block_dim, int) or not 32 <= block_dim <= 1024 or block_dim % 32:
        raise ValueError(f"{name} must be a multiple of 32 in [32, 1024], got {name}={block_dim!r}")
    return block_dim


def check_max_blocks(max_blocks, lean: bool, name: str = "max_blocks") -> int:
    """Validate the ``max_blocks`` launch knob and return the value for ``wp.launch`` (0 = no cap);
    ``name``: the knob's name in the error messages.

    ``max_blocks``: None (one thread per node, as many blocks as the lattice needs) or an int in
    [1, 2**31 - 1], the cap on the number of CUDA blocks of the stream-collide launch (a persistent
    grid: each thread then loops over ceil(ncell / (max_blocks * block_dim)) nodes). It needs the
    grid-stride form of the kernel (``lean=False``): the lean kernel has no loop, a capped grid
    would leave nodes unvisited, so ``lean=True`` with a ``max_blocks`` raises ValueError (Warp itself
    raises RuntimeError there on CUDA only and ignores ``max_blocks`` on the CPU)."""
    if max_blocks is None:
        return 0
    if isinstance(max_blocks, bool) or not isinstance(max_blocks, (int, np.integer)) \
            or not 1 <= int(max_blocks) <= MAX_BLOCKS_LIMIT:
        raise ValueError(f"{name} must be None or an int in [1, 2**31 - 1] (CUDA blocks of the "
                         f"stream-collide launch), got {name}={max_blocks!r}")
    if lean:
        raise ValueError(f"{name}={max_blocks!r} needs the grid-stride kernel (lean=False): the lean kernel "
                         f"has one thread per node and no loop, a capped grid would skip nodes")
    return int(max_blocks)


def check_sweep(sweep) -> str:
    """``sweep`` if it is one of :data:`SWEEPS`, else ValueError naming it."""
    if sweep not in SWEEPS:
        raise ValueError(f"sweep must be one of {SWEEPS}, got sweep={sweep!r}")
    return sweep


def check_bbox_reduce(bbox_reduce) -> str:
    """``bbox_reduce`` if it is one of :data:`BBOX_REDUCES`, else ValueError naming it."""
    if not isinstance(bbox_reduce, str) or bbox_reduce not in BBOX_REDUCES:
        raise ValueError(f"bbox_reduce must be one of {BBOX_REDUCES}, got bbox_reduce={bbox_reduce!r}")
    return bbox_reduce


def _flag(name: str, value, optional: bool) -> None:
    if value is None and optional:
        return
    if not isinstance(value, (bool, np.bool_)):
        allowed = "None, True or False" if optional else "True or False"
        raise ValueError(f"{name} must be {allowed}, got {name}={value!r}")


@dataclass(frozen=True)
class LaunchConfig:
    """All launch and scheduling knobs of the fluid step and of the coupled IBM step (immutable;
    :func:`dataclasses.replace` gives a variant). Construction validates every knob (ValueError
    naming the knob and its value). A knob left None is decided per device by :meth:`for_device`,
    which the solvers call on the configuration they are given.

    The fluid's stream-collide launch (:class:`lbib.fluid.FluidSolver`, and the coupled step's
    fluid launches):

    Attributes:
        block_dim: CUDA threads per block (a multiple of 32 in [32, 1024]). Larger blocks mean fewer
            blocks to schedule, smaller ones a shorter tail of the last wave (``lbib bench fluid
            --variants`` times 128 and 512 against the default).
        min_blocks: CUDA launch bounds, the number of ``block_dim`` blocks per SM the compiler must
            fit (it caps the registers per thread at 65536 / (block_dim * min_blocks): more resident
            threads, at the risk of spills), or None (the compiler's choice). min_blocks * block_dim
            must stay <= 2048.
        lean: one thread per node without Warp's grid-stride loop: fewer instructions and registers
            (on sm_90 the float32 TRT kernel needs 56 registers instead of 80), but no ``max_blocks``.
            False: Warp's grid-stride form (on CUDA another compilation of the node update, equal to
            float round-off).
        max_blocks: with ``lean=False``, the cap on the CUDA blocks of the launch (a persistent grid,
            e.g. a small multiple of the SM count: each thread loops over ceil(ncell / (max_blocks *
            block_dim)) nodes, which removes the tail of a last partial wave, at the cost of the
            loop), or None (one thread per node). Ignored by Warp on the CPU.
        sweep: the node order, one of :data:`SWEEPS`: "alternate" lets every other step start on the
            populations still in the L2 cache; "forward" always runs from node 0.
        pdl: programmatic dependent launch of the fluid step: the kernel form that may run behind a
            programmatic edge of a CUDA graph (each block first lets the next launch start, then
            waits for its predecessor before its first load), with the consecutive steps of
            :meth:`lbib.fluid.FluidSolver.run`'s graphs joined by such edges, so that each launch
            overlaps its predecessor's tail. None: :func:`default_pdl` (on for sm_90 and newer).
        graph_pairs: pairs of steps per CUDA graph that ``FluidSolver.run`` and ``IBMSolver.run``
            replay (besides a one-pair graph for the rest): longer graphs cost fewer graph launches,
            and more capture and memory once (an int >= 1).

    The coupled step (:class:`lbib.coupled.IBMSolver`):

    Attributes:
        use_graph: on CUDA, ``IBMSolver.run`` replays captured graphs of step pairs (no host work per
            step) instead of issuing every launch from the host.
        fused: the four fused launches of :mod:`lbib.ibm.fused`, the force field and u only in a box
            around the particle; False: the reference formulation (every term, the spreading, the
            interior and counter forces and the interpolation as launches of their own, the whole
            force field zeroed and u written everywhere each step: slower, and the state's rho and u
            arrays written by every step). Both give the same result to round-off (on the CPU bit
            for bit).
        overlap: the overlapped fused step (needs ``fused``): the step's fluid kernel split into a
            bulk launch and a launch over the particle's region, the particle kernels beside the
            bulk on a high-priority stream, which hides most of their latency. Its limit: each end
            of the particle's integer bounding box may move at most one node per step (a lattice
            velocity below 1; ``IBMSolver.check`` raises otherwise). None: on for the fused step on
            every device: on CUDA for the overlap; on the CPU, where there is nothing to overlap,
            because every node of the bulk launch takes the one uniform force (g plus the counter
            force, the same for all its nodes, instead of a per-node force) and none of the box's
            per-node work, which makes the step cheaper (docs/performance.md).
        coupled_pdl: programmatic edges into the coupled step's lattice-wide fluid launch in
            ``IBMSolver.run``'s graphs (the launch's dispatch overlaps its predecessors' tails). Off
            by default: on an H100 it made the coupled step about 1 us slower. With ``fused=False``
            it needs ``pdl=True`` (the reference step launches the fluid solver's own kernel).
        chain_pdl: programmatic edges into the particle's kernels (K1, K2, K4 of the fused step and,
            overlapped, the region launch): the next kernel of the particle's chain is resident when
            its predecessor ends, instead of a graph node's launch later. Needs ``fused``. None: on
            for the fused step on sm_90 and newer, where the chain of small kernels is the overlapped
            step's critical path (H200: about 6 us of 60 per step).
        region_block: CUDA threads per block of the overlapped step's region launch (with its own
            launch bounds left to the compiler); None: ``block_dim`` and ``min_blocks``. Beside the
            bulk launch an SM has only a few thousand free registers: a small region block fits into
            them at once instead of waiting for a bulk block to retire (64: about 0.8 us per step off
            256 on an H100).
        region_max_blocks: the region launch in Warp's grid-stride form on that many CUDA blocks
            (each thread loops over the region's nodes, so no block is dispatched only to return),
            or None (one thread per node of the largest region; those beyond this step's region
            return at once). An experiment ``lbib bench fluid --coupled`` times.
        bbox_reduce: how the fused step reduces each particle's integer bounding box (in K4, for the
            next step, and at the start of every ``run``/``step`` call), one of
            :data:`BBOX_REDUCES`: "atomic", six integer atomics per vertex; "block", the six bounds
            reduced over each thread block first, then six atomics per block and particle present.
            All of a particle's per-vertex atomics go to the same six addresses and serialise in the
            L2; the block reduction trades them for a tile reduction (and its barriers) per block and
            particle; "auto" (the default), "block" for several particles on CUDA and "atomic"
            otherwise (:func:`bbox_reduce_for`). The kernels are built for the one chosen (a
            static switch).
            Both give the same boxes (integer min and max are exact in any order), so the choice
            never changes a result; the reference step (``fused=False``) has no bounding box and ignores it. ``lbib bench fluid``
            times the other value in a coupled row of its own on CUDA.
        bulk_early_exit: the overlapped step's bulk launch returns at once at a node of a
            particle's region, before its pull (True), or computes the node and only skips its store
            (False: on CUDA the region test's bounding-box loads then wait beside the pull's instead of
            delaying it). None: True on the CPU, where a launch's threads run one after the other and
            the region's nodes would otherwise be computed twice; False on CUDA.
        static_shape: the stream-collide kernels (the fluid's and the coupled step's) built for the
            lattice's sizes, with the native population storage: the node index split, the pull's
            periodic offsets and every population address fold into constants, fewer instructions
            and registers per node; one compile per lattice shape (about 1 s on the CPU). The same
            integer values either way, so the same populations. None: True on the CPU, whose kernel
            cost is its instructions; False on CUDA (one kernel for every lattice).
    """

    block_dim: int = 256
    min_blocks: int | None = None
    lean: bool = True
    max_blocks: int | None = None
    sweep: str = "alternate"
    pdl: bool | None = None
    graph_pairs: int = 8
    use_graph: bool = True
    fused: bool = True
    overlap: bool | None = None
    coupled_pdl: bool = False
    chain_pdl: bool | None = None
    region_block: int | None = 64
    region_max_blocks: int | None = None
    bbox_reduce: str = "auto"
    bulk_early_exit: bool | None = None
    static_shape: bool | None = None

    def __post_init__(self):
        check_block_dim(self.block_dim)
        mb = self.min_blocks
        if mb is not None and (isinstance(mb, bool) or not isinstance(mb, int) or not 1 <= mb <= 32
                               or mb * self.block_dim > 2048):
            raise ValueError(f"min_blocks must be None or an int >= 1 with min_blocks * block_dim <= 2048, "
                             f"got min_blocks={mb!r} (block_dim={self.block_dim})")
        for name, optional in (("lean", False), ("pdl", True), ("use_graph", False), ("fused", False),
                               ("overlap", True), ("coupled_pdl", False), ("chain_pdl", True),
                               ("bulk_early_exit", True), ("static_shape", True)):
            _flag(name, getattr(self, name), optional)
        check_max_blocks(self.max_blocks, bool(self.lean))
        check_sweep(self.sweep)
        check_bbox_reduce(self.bbox_reduce)
        gp = self.graph_pairs
        if isinstance(gp, bool) or not isinstance(gp, (int, np.integer)) or gp < 1:
            raise ValueError(f"graph_pairs must be an int >= 1, got graph_pairs={gp!r}")
        if self.region_block is not None:
            check_block_dim(self.region_block, "region_block")
        if self.region_max_blocks is not None:
            check_max_blocks(self.region_max_blocks, False, "region_max_blocks")
        if self.overlap and not self.fused:
            raise ValueError("overlap=True needs the fused step (fused=True), got fused=False")
        if self.chain_pdl and not self.fused:
            raise ValueError("chain_pdl=True needs the fused step (fused=True), got fused=False")
        if self.coupled_pdl and not self.fused and self.pdl is False:
            raise ValueError("coupled_pdl=True with fused=False needs pdl=True (the reference step launches the "
                             "fluid solver's own kernel), got pdl=False")
        for name in ("lean", "pdl", "use_graph", "fused", "overlap", "coupled_pdl", "chain_pdl", "bulk_early_exit",
                     "static_shape"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, bool(value))
        for name in ("max_blocks", "graph_pairs", "region_max_blocks"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, int(value))

    @classmethod
    def for_device(cls, device, **knobs) -> LaunchConfig:
        """The configuration for ``device`` (a Warp device or its name), with the given ``knobs``
        and every knob left None decided here:

        - ``pdl``: :func:`default_pdl` (CUDA sm_90 and newer);
        - ``overlap``: ``fused`` (on every device);
        - ``chain_pdl``: ``fused`` and :func:`default_pdl`;
        - ``bulk_early_exit`` and ``static_shape``: on the CPU.

        The result has no None among these five (a resolved configuration)."""
        cfg = cls(**knobs)
        dev = wp.get_device(device)
        return replace(cfg,
                       pdl=default_pdl(dev) if cfg.pdl is None else cfg.pdl,
                       overlap=cfg.fused if cfg.overlap is None else cfg.overlap,
                       chain_pdl=(cfg.fused and default_pdl(dev)) if cfg.chain_pdl is None else cfg.chain_pdl,
                       bulk_early_exit=(not dev.is_cuda) if cfg.bulk_early_exit is None else cfg.bulk_early_exit,
                       static_shape=(not dev.is_cuda) if cfg.static_shape is None else cfg.static_shape)

    def resolved(self, device) -> LaunchConfig:
        """This configuration with its None knobs decided for ``device`` (:meth:`for_device`)."""
        return type(self).for_device(device, **{f.name: getattr(self, f.name) for f in fields(self)})

    def coupled_fluid_launch(self, part: str) -> LaunchConfig:
        """The configuration of the fused coupled step's stream-collide launch ``part`` ("all" and
        "bulk": the lattice-wide launch, whose kernel form has the grid-dependency wait with
        ``coupled_pdl``; "region": the overlapped step's region launch, one of the particle's chain:
        ``region_block``, ``region_max_blocks`` and ``chain_pdl``), as the ``launch`` argument of
        :func:`lbib.fluid.record_ibm_stream_collide` (there ``pdl`` selects the kernel form)."""
        if part != "region":
            return replace(self, pdl=self.coupled_pdl)
        block_dim, min_blocks = self.block_dim, self.min_blocks
        if self.region_block is not None:
            block_dim, min_blocks = self.region_block, None
        lean, max_blocks = self.lean, self.max_blocks
        if self.region_max_blocks is not None:  # grid-stride: each thread loops over the region's nodes
            lean, max_blocks = False, self.region_max_blocks
        return replace(self, block_dim=block_dim, min_blocks=min_blocks, lean=lean, max_blocks=max_blocks,
                       pdl=self.chain_pdl)
