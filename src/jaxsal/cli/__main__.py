"""``python -m jaxsal.cli``."""

import sys

from jaxsal.cli import main

sys.exit(main())
