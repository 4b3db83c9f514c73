"""``python -m fcsitl.plant``: the plant simulator process."""

import sys

from .app import main

sys.exit(main())
