"""bead_model: Stokesian dynamics of bead models (ring polymer, capsule) with Oseen or Blake mobility.

The particle mechanics live in :mod:`bead_model.particles` and are shared with :mod:`lbib`.
"""

from . import mobility_printed  # noqa: F401 - registers the diagnostic "blake_printed" mobility
