"""``python -m sb3_sacha.cli``: the same as the ``sb3-sacha`` console script."""

import sys

from sb3_sacha.cli import main

sys.exit(main())
