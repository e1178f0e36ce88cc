"""A short-range repulsion between the vertices of different particles (membrane-membrane contact),
so that two membranes pressed together by the flow do not cross.

Energy (the harmonic soft-sphere overlap potential, as in O'Hern, Silbert, Liu & Nagel, Phys. Rev.
E 68, 011306 (2003), between vertices):

    U = eps/2 sum_{i<j, p(i) != p(j), r_ij < r_c} (r_c - r_ij)^2

over pairs of vertices i, j of *different* particles p(i) != p(j) (a particle's own vertices never
repel: its membrane terms hold it together), r_ij = |x_i - x_j|. Parameters, in the bead model's
(or lattice) units:

- ``strength`` eps > 0 [force/length = energy/length^2]: the stiffness of one contact; the force on
  a vertex from one partner is eps (r_c - r) along x_i - x_j, at most eps r_c (at r -> 0);
- ``range`` r_c > 0 [length]: the cutoff; U and the force are exactly zero for r >= r_c, and both
  are continuous there (the force goes linearly to zero).

Forces F_i = -grad_i U = sum_j eps (r_c - r_ij) (x_i - x_j) / r_ij. Each pair is evaluated by both
of its threads with the separation negated (an exact operation), so F_ji = -F_ij bitwise and the
total force sums to zero to round-off (Newton's third law; the potential is central, so the
torque sums to zero too).

Explicit time-step limit (forward Euler and Heun are stable for dt lambda <= 2 on the real axis):
the pair's Hessian is ``eps r^r^ - eps (r_c/r - 1) (I - r^r^)``; its stiff, radial part acts on the
separation s of the two vertices, ds/dt = -2 eps (mu0 - mu_ij) (s - r_c), with mu0 = 1 / (6 pi
eta a) the Stokes mobility of a bead of radius a and mu_ij >= 0 the pair mobility along the line
(which only lowers the rate). With z partners within r_c of a vertex the contacts' stiffness is at
most 2 z eps (Gershgorin), so the linearised contact dynamics is stable for

    dt <= dt_rep = 1 / (z eps mu0) = 6 pi eta a / (z eps)      (:func:`repulsion_step_limit`)

with z = :func:`contact_partners` of the partner's reference mesh. The bound is conservative: the
largest eigenvalue of M K of capsules pressed together (dense M and K, RPY) gives a limit several
times larger (tests/test_particles_repulsion.py). Near-contact beads need an overlap-safe mobility
(RPY): the Oseen tensor of two beads closer than 1.5 a makes their relative mobility negative.
"""
from __future__ import annotations

import math
from typing import Any

import numpy as np
import warp as wp
from scipy.spatial import cKDTree

from ._common import ForceTerm, check_arrays, check_dtype, host_positions, positive, replay_launch

__all__ = ["MembraneRepulsion", "contact_partners", "repulsion_step_limit"]


@wp.kernel
def _repulsion_kernel(x: wp.array(dtype=Any), span: wp.array(dtype=wp.vec2i), eps: Any, rc: Any,
                      f: wp.array(dtype=Any)):
    # thread i sums over the vertices outside its own particle's range [span[i][0], span[i][1])
    i = wp.tid()
    xi = x[i]
    acc = xi * eps * type(eps)(0.0)
    lo = span[i][0]
    hi = span[i][1]
    n = x.shape[0]
    rc2 = rc * rc
    for j in range(n):
        if j < lo or j >= hi:
            d = xi - x[j]
            r2 = wp.dot(d, d)
            if r2 < rc2 and r2 > type(eps)(0.0):
                r = wp.sqrt(r2)
                acc = acc + d * (eps * (rc - r) / r)
    f[i] = f[i] + acc


class MembraneRepulsion(ForceTerm):
    """The repulsion U of the module docstring between the vertices of different particles laid
    side by side in one position array (particle k owns the vertices ``offsets[k] ...
    offsets[k+1] - 1``, as :class:`bead_model.particles.group.ParticleGroup` lays them out).

    Args:
        offsets: (P + 1,) int, increasing, offsets[0] = 0: the vertex ranges of the P particles.
        strength: eps > 0 [force/length]; range: r_c > 0 [length].
        dtype: wp.float32 or wp.float64; device: Warp device.

    Attributes: name ``"membrane_repulsion"``, strength, range, offsets (numpy (P + 1,) int64),
    owner (numpy (N,) int64: the particle of each vertex), n_vertices (N = offsets[-1]), count (= N),
    dtype, device. One thread per vertex, each over all N vertices (O(N^2), as the mobility product).
    """

    name = "membrane_repulsion"

    def __init__(self, offsets, strength: float, range: float, dtype, device):
        self.dtype = check_dtype(dtype)
        self.device = wp.get_device(device)
        self.strength = positive("strength", strength)
        self.range = positive("range", range)
        off = np.asarray(offsets, dtype=np.int64)
        if off.ndim != 1 or len(off) < 2 or off[0] != 0 or np.any(np.diff(off) <= 0):
            raise ValueError(f"offsets must be increasing from 0 with at least one particle, got {off.tolist()}")
        self.offsets = off
        self.n_vertices = int(off[-1])
        self.count = self.n_vertices
        self.owner = np.repeat(np.arange(len(off) - 1), np.diff(off))
        span = np.stack([off[self.owner], off[self.owner + 1]], axis=1).astype(np.int32)
        self.span = wp.array(span, dtype=wp.vec2i, device=self.device)
        self._freeze()

    def eval_forces(self, positions: wp.array, forces: wp.array) -> None:
        """Accumulate ``-grad U`` into ``forces`` (wp.array of vec3, shape (N,), on ``device``)."""
        check_arrays(self, positions, forces)
        replay_launch(self, _repulsion_kernel, positions, forces,
                      [self.span, self.dtype(self.strength), self.dtype(self.range)])

    def pairs(self, positions) -> tuple[np.ndarray, np.ndarray]:
        """The interacting pairs at ``positions`` ((N, 3), Warp or numpy): ``(i, j)`` int arrays,
        i < j, vertices of different particles closer than r_c, and their distances (float64)."""
        x = host_positions(positions)
        ij = cKDTree(x).query_pairs(self.range, output_type="ndarray")
        ij = ij[self.owner[ij[:, 0]] != self.owner[ij[:, 1]]] if len(ij) else ij.reshape(0, 2)
        r = np.linalg.norm(x[ij[:, 0]] - x[ij[:, 1]], axis=1)
        keep = r < self.range
        return ij[keep], r[keep]

    def energy(self, positions) -> float:
        """U (host float64) at ``positions``."""
        _, r = self.pairs(positions)
        return float(0.5 * self.strength * np.sum((self.range - r) ** 2))


def contact_partners(reference_positions, range: float) -> int:
    """An upper bound of the vertices of a membrane within ``range`` [length] of any point of a
    facing body: the most vertices of ``reference_positions`` ((N, 3) float64, the membrane's rest
    shape) in a ball of radius ``range + h`` about one of them, h the largest distance from a vertex
    to its nearest neighbour (any point of the surface is within h of a vertex). At least 1."""
    x = np.asarray(reference_positions, dtype=np.float64)
    tree = cKDTree(x)
    h = float(np.max(tree.query(x, k=2)[0][:, 1])) if len(x) > 1 else 0.0
    counts = tree.query_ball_point(x, float(range) + h, return_length=True)
    return max(1, int(np.max(counts)))


def repulsion_step_limit(strength: float, bead_radius: float, eta: float, partners: int) -> float:
    """``dt_rep = 6 pi eta a / (z eps)`` [time]: the explicit time-step limit of the repulsion's
    contacts (module docstring), for strength eps [force/length], bead radius a [length],
    viscosity eta and ``partners`` z (:func:`contact_partners`)."""
    mu0 = 1.0 / (6.0 * math.pi * float(eta) * float(bead_radius))
    return 1.0 / (int(partners) * float(strength) * mu0)
