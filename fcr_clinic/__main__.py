"""Allow ``python -m fcr_clinic``."""

import sys

from fcr_clinic.cli import main

sys.exit(main())
