"""``python -m vishard7_qp`` = ``vishard7-qp``."""

import sys

from .apps.cli import main

sys.exit(main())
