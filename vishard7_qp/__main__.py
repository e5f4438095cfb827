"""``python -m vishard7_qp`` = ``vishard7-qp``."""

import sys

from .cli import main

sys.exit(main())
