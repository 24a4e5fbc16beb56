"""``python -m planck_bayes`` is the ``planck-bayes`` command."""

import sys

from planck_bayes.cli import main

sys.exit(main())
