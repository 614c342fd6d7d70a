"""``python -m jaxposture.cli``."""

import sys

from . import main

sys.exit(main())
