"""``python -m console``: run the operator console (``cdpr console``)."""

import sys

from console.app import main

if __name__ == "__main__":
    sys.exit(main())
