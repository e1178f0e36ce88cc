"""The particle's force terms for a batch of B members in one launch each.

Every member is the same particle (the same reference mesh: N vertices, triangles, hinges, rest
angles), with its own parameters: the moduli (G, Skalak's C, kappa, k_v, k_a; the ring's k, b and kappa) and the
external force. Member ``b`` owns the vertices ``b N ... b N + N - 1`` of the flat ``(B N,)`` position
and force arrays. Each kernel is a 2-D launch over (member, element) that calls the element's one
implementation (``bead_model.particles``: :func:`neo_hookean_triangle_forces`,
:func:`skalak_triangle_forces`, :func:`dihedral_hinge_forces`, :func:`volume_triangle`,
:func:`area_triangle`,
:func:`constraint_scale`), with the member's parameter read from a ``(B,)`` array. A member whose
``active`` flag is 0 is skipped, so a diverged member costs nothing and touches nothing.

On the CPU Warp runs a launch's threads in order (member-major), so each member's forces are
accumulated in the same order as its single run: the batch is bitwise equal to B single runs there.
Units: the bead model's own; positions and forces ``wp.vec3d`` (float64), as in
:class:`bead_model.solver.BeadSolver`.
"""
from __future__ import annotations

import numpy as np
import warp as wp

from ..particles.bending import dihedral_hinge_forces
from ..particles.conservation import area_triangle, constraint_scale, volume_triangle
from ..particles.membrane import TriangleMembrane

__all__ = ["BatchedTerm", "batched_terms", "batch_mismatch", "check_same_particle"]


def _triangle_law_batch(element):
    """The batched force kernel of a membrane law's element function (the single run's
    :func:`bead_model.particles.membrane.triangle_law_kernel`, with a member axis): thread (b, t) is
    triangle t of member b (vertices ``b n ...``), ``g``, ``c`` per member."""

    @wp.kernel(name=f"{element.key.strip('_')}_batch", module="unique")
    def kernel(x: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i), dm_inv: wp.array(dtype=wp.vec4d),
               area0: wp.array(dtype=wp.float64), g: wp.array(dtype=wp.float64), c: wp.array(dtype=wp.float64),
               n: int, active: wp.array(dtype=wp.int32), f: wp.array(dtype=wp.vec3d)):
        b, t = wp.tid()
        if active[b] == 0:
            return
        o = b * n
        i0 = tris[t][0] + o
        i1 = tris[t][1] + o
        i2 = tris[t][2] + o
        h1, h2 = element(x[i0], x[i1], x[i2], dm_inv[t], area0[t], g[b], c[b])
        wp.atomic_sub(f, i1, h1)
        wp.atomic_sub(f, i2, h2)
        wp.atomic_add(f, i0, h1 + h2)

    return kernel


@wp.kernel
def _dihedral_batch(x: wp.array(dtype=wp.vec3d), hinges: wp.array(dtype=wp.vec4i), theta0: wp.array(dtype=wp.float64),
                    kappa: wp.array(dtype=wp.float64), n: int, active: wp.array(dtype=wp.int32),
                    f: wp.array(dtype=wp.vec3d)):
    b, t = wp.tid()
    if active[b] == 0:
        return
    o = b * n
    h = hinges[t]
    fi, fj, fk, fl = dihedral_hinge_forces(x[h[0] + o], x[h[1] + o], x[h[2] + o], x[h[3] + o], kappa[b], theta0[t])
    wp.atomic_add(f, h[0] + o, fi)
    wp.atomic_add(f, h[1] + o, fj)
    wp.atomic_add(f, h[2] + o, fk)
    wp.atomic_add(f, h[3] + o, fl)


@wp.kernel
def _volume_sum_batch(x: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i), n: int,
                      active: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.float64), grad: wp.array(dtype=wp.vec3d)):
    b, t = wp.tid()
    if active[b] == 0:
        return
    o = b * n
    tri = tris[t]
    p = x[o]  # the member's first vertex, as the single run's x[0]
    dv, g0, g1, g2 = volume_triangle(x[tri[0] + o] - p, x[tri[1] + o] - p, x[tri[2] + o] - p)
    wp.atomic_add(out, b, dv)
    wp.atomic_add(grad, tri[0] + o, g0)
    wp.atomic_add(grad, tri[1] + o, g1)
    wp.atomic_add(grad, tri[2] + o, g2)


@wp.kernel
def _area_sum_batch(x: wp.array(dtype=wp.vec3d), tris: wp.array(dtype=wp.vec3i), n: int,
                    active: wp.array(dtype=wp.int32), out: wp.array(dtype=wp.float64), grad: wp.array(dtype=wp.vec3d)):
    b, t = wp.tid()
    if active[b] == 0:
        return
    o = b * n
    tri = tris[t]
    da, g0, g1, g2 = area_triangle(x[tri[0] + o], x[tri[1] + o], x[tri[2] + o])
    wp.atomic_add(out, b, da)
    wp.atomic_add(grad, tri[0] + o, g0)
    wp.atomic_add(grad, tri[1] + o, g1)
    wp.atomic_add(grad, tri[2] + o, g2)


@wp.kernel
def _constraint_force_batch(grad: wp.array(dtype=wp.vec3d), q: wp.array(dtype=wp.float64),
                            k_over_q0: wp.array(dtype=wp.float64), q0: wp.array(dtype=wp.float64),
                            denominator: wp.float64, n: int, active: wp.array(dtype=wp.int32),
                            f: wp.array(dtype=wp.vec3d)):
    b, v = wp.tid()
    if active[b] == 0:
        return
    k = b * n + v
    f[k] = f[k] + grad[k] * constraint_scale(k_over_q0[b], q[b], q0[b], denominator)
    grad[k] = wp.vec3d()


@wp.kernel
def _uniform_force_batch(f_each: wp.array(dtype=wp.vec3d), n: int, active: wp.array(dtype=wp.int32),
                         f: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    if active[b] == 0:
        return
    wp.atomic_add(f, b * n + i, f_each[b])


@wp.kernel
def _ring_spring_batch(x: wp.array(dtype=wp.vec3d), bonds: wp.array(dtype=wp.vec2i), k: wp.array(dtype=wp.float64),
                       rest: wp.array(dtype=wp.float64), n: int, active: wp.array(dtype=wp.int32),
                       f: wp.array(dtype=wp.vec3d)):
    b, t = wp.tid()
    if active[b] == 0:
        return
    o = b * n
    i = bonds[t][0] + o
    j = bonds[t][1] + o
    d = x[j] - x[i]
    r = wp.length(d)
    fj = d * (-k[b] * (r - rest[b]) / r)  # the single-run kernel's arithmetic (particles.ring)
    wp.atomic_add(f, j, fj)
    wp.atomic_sub(f, i, fj)


@wp.kernel
def _ring_bending_batch(x: wp.array(dtype=wp.vec3d), n: int, kappa: wp.array(dtype=wp.float64),
                        active: wp.array(dtype=wp.int32), f: wp.array(dtype=wp.vec3d)):
    b, i = wp.tid()
    if active[b] == 0:
        return
    o = b * n
    im = (i + n - 1) % n + o
    ip = (i + 1) % n + o
    ua = x[i + o] - x[im]
    ub = x[ip] - x[i + o]
    la = wp.length(ua)
    lb = wp.length(ub)
    ea = ua / la
    eb = ub / lb
    c = wp.dot(ea, eb)
    dvdc = -kappa[b] / (wp.float64(2.0) * (wp.float64(1.0) + c))
    dc_dua = (eb - ea * c) / la
    dc_dub = (ea - eb * c) / lb
    wp.atomic_add(f, im, dc_dua * dvdc)
    wp.atomic_add(f, i + o, (dc_dub - dc_dua) * dvdc)
    wp.atomic_sub(f, ip, dc_dub * dvdc)


def _member_values(terms, attr) -> np.ndarray:
    return np.array([float(getattr(t, attr)) for t in terms], dtype=np.float64)


class BatchedTerm:
    """One force term of the particle, for all B members: its launches over (member, element).

    Attributes:
        name: the single term's name (``"neo_hookean"``, ``"skalak"``, ``"volume"``, ...); count: elements per
        member; n_members: B; device. ``scratch``: (B,) float64, the members' volume or area after
        an evaluation (constraints only).
    """

    def __init__(self, terms: list, n: int, device):
        t0 = terms[0]
        self.name, self.count, self.n, self.n_members = t0.name, t0.count, int(n), len(terms)
        self.device = wp.get_device(device)
        arr = lambda v, dt=wp.float64: wp.array(v, dtype=dt, device=self.device)  # noqa: E731
        self.scratch = None
        self.law_kernel = None  # a membrane law's batched kernel (its element function with a member axis)
        name = self.name
        if isinstance(t0, TriangleMembrane):
            self.law_kernel = _triangle_law_batch(type(t0).element)
            self.args = [t0.triangles, t0.dm_inv, t0.area0, arr(_member_values(terms, "shear_modulus")),
                         arr(np.array([t.law_parameter() for t in terms], dtype=np.float64))]
        elif name == "dihedral_bending":
            self.args = [t0.hinges, t0.theta0, arr(_member_values(terms, "kappa"))]
        elif name in ("volume", "area"):
            ref = "v0" if name == "volume" else "a0"
            q0 = _member_values(terms, ref)
            # the single run's factor: dtype(modulus / reference), here in float64
            k_over_q0 = np.array([float(t.modulus) / float(getattr(t, ref)) for t in terms], dtype=np.float64)
            self.scratch = wp.zeros(self.n_members, dtype=wp.float64, device=self.device)
            self.gradient = wp.zeros(self.n_members * self.n, dtype=wp.vec3d, device=self.device)
            self.sum_kernel = _volume_sum_batch if name == "volume" else _area_sum_batch
            self.denominator = wp.float64(6.0 if name == "volume" else 2.0)
            self.args = [t0.triangles, arr(k_over_q0), arr(q0)]
        elif name == "external_force":
            each = np.stack([t.total_force / t.n_vertices for t in terms])
            self.args = [arr(each, wp.vec3d)]
        elif name == "ring_spring":
            self.args = [t0.bonds, arr(_member_values(terms, "k")), arr(_member_values(terms, "rest_length"))]
        elif name == "ring_bending":
            self.args = [arr(_member_values(terms, "kappa"))]
        else:
            raise ValueError(f"term {name!r} has no batched form (known: {sorted(BATCHED_TERMS)})")
        if any(str(t.device) != str(self.device) for t in terms):
            raise ValueError(f"term {name!r}: every member's term must be on {self.device}")

    def eval_forces(self, positions: wp.array, forces: wp.array, active: wp.array) -> None:
        """Accumulate this term's forces of every active member into ``forces`` (``(B N,)`` vec3d)."""
        if self.count == 0 or self.n_members == 0:
            return
        dim, dev, n, name = (self.n_members, self.count), self.device, self.n, self.name
        if self.law_kernel is not None:
            wp.launch(self.law_kernel, dim=dim, inputs=[positions, *self.args, n, active], outputs=[forces], device=dev)
        elif name == "dihedral_bending":
            wp.launch(_dihedral_batch, dim=dim, inputs=[positions, *self.args, n, active], outputs=[forces], device=dev)
        elif name in ("volume", "area"):
            tris, k_over_q0, q0 = self.args
            self.scratch.zero_()
            wp.launch(self.sum_kernel, dim=dim, inputs=[positions, tris, n, active], outputs=[self.scratch, self.gradient],
                      device=dev)
            wp.launch(_constraint_force_batch, dim=(self.n_members, n),
                      inputs=[self.gradient, self.scratch, k_over_q0, q0, self.denominator, n, active],
                      outputs=[forces], device=dev)
        elif name == "external_force":
            wp.launch(_uniform_force_batch, dim=dim, inputs=[self.args[0], n, active], outputs=[forces], device=dev)
        elif name == "ring_spring":
            wp.launch(_ring_spring_batch, dim=dim, inputs=[positions, *self.args, n, active], outputs=[forces], device=dev)
        else:  # ring_bending
            wp.launch(_ring_bending_batch, dim=dim, inputs=[positions, n, self.args[0], active], outputs=[forces],
                      device=dev)


#: the single terms that have a batched form (the names of :mod:`bead_model.particles`' terms)
BATCHED_TERMS = ("neo_hookean", "skalak", "dihedral_bending", "volume", "area", "external_force", "ring_spring", "ring_bending")


def batch_mismatch(particles: list) -> str | None:
    """Why ``particles`` cannot be one batch, in words naming the first member that differs, or None
    when they can: every member the same particle up to its parameters (the same kind, vertex
    count, float64, term names in the same order, and bitwise the same reference mesh: positions,
    triangles or bonds)."""
    if not particles:
        return "a batch needs at least one member"
    p0 = particles[0]
    for k, p in enumerate(particles):
        if p.dtype != wp.float64:
            return f"member {k}: particle dtype {p.dtype!r}; batches are float64 (as BeadSolver)"
        why = None
        if p.kind != p0.kind or p.n_vertices != p0.n_vertices:
            why = f"is a {p.kind} of {p.n_vertices} vertices, member 0 a {p0.kind} of {p0.n_vertices}"
        elif p.term_names != p0.term_names:
            why = f"has terms {p.term_names}, member 0 {p0.term_names}"
        elif not np.array_equal(p.reference_positions, p0.reference_positions):
            why = "has another reference shape (edge length or mesh)"
        elif p.kind == "capsule" and not np.array_equal(p.triangles_np, p0.triangles_np):
            why = "has other triangles"
        elif p.kind == "ring" and not np.array_equal(p.bonds_np, p0.bonds_np):
            why = "has other bonds"
        if why:
            return f"member {k} {why}: members of a batch share the particle's mesh and terms"
    return None


def check_same_particle(particles: list) -> None:
    """Raise ValueError unless every member is the same particle up to its parameters
    (:func:`batch_mismatch`, whose words the error carries)."""
    why = batch_mismatch(particles)
    if why is not None:
        raise ValueError(why)


def batched_terms(particles: list, device) -> list[BatchedTerm]:
    """The batched terms of a list of B particles (:func:`check_same_particle`), in the single
    particle's evaluation order."""
    check_same_particle(particles)
    n = particles[0].n_vertices
    return [BatchedTerm([p.terms[i] for p in particles], n, device) for i in range(len(particles[0].terms))]
