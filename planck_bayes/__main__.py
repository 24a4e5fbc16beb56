"""``python -m planck_bayes`` is the ``planck-bayes`` command."""

import sys

from .cli import main

sys.exit(main())
