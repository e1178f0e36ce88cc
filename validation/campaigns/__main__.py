"""``python -m validation.campaigns FILE [options]``: the same as ``lbib campaign``."""
import sys

from .cli import main

sys.exit(main())
