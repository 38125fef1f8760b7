"""``python -m nsjax.reproduce``: train and evaluate the thesis's experiments and write one
report (docs/REPRODUCTION.md and its JSON); the CLI lives in ``nsjax.cli.reproduce``."""

import sys

from nsjax.cli.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
