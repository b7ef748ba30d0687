"""``python -m meshmark_jax.cli``: the ``meshmark`` command."""

import sys

from . import main

sys.exit(main())
