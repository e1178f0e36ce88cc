"""lbib: D3Q19 lattice Boltzmann fluid (BGK/TRT, Guo forcing) in NVIDIA Warp, with the immersed
boundary coupling of the particles of :mod:`bead_model.particles`.

Lattice units throughout: dx = dt = 1, c_s^2 = 1/3, nu = (tau - 1/2)/3, eta = rho nu.
Paper frame: flow along y, walls normal to x at x = -d and x = +d.
"""
