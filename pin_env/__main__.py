"""``python -m pin_env``: the pin-env command line."""

import sys

from pin_env.cli import main

sys.exit(main())
