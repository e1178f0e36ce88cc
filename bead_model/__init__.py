"""bead_model: Stokesian dynamics of bead models (ring polymer, capsule) with Oseen or Blake mobility.

The particle mechanics live in :mod:`bead_model.particles` and are shared with :mod:`lbib`.
"""
