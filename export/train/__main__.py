"""``python -m export.train``: see ``export.train.loop``."""

import sys

from .loop import main

sys.exit(main())
