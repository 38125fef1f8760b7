"""Evaluate a train.py run: ``python eval.py RUN_DIR [--threshold 2.5] [--gif] [--out DIR]``.

The entry point; the CLI lives in ``nsjax.cli.evaluate`` (``python -m nsjax.cli.evaluate`` is
the same program).
"""

import sys

from nsjax.cli.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
