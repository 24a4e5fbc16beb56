"""``python -m planck_bayes`` is the ``planck-bayes`` command."""

import sys

from planck_bayes._entry import main

sys.exit(main())
