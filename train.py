"""Train PPO with novelty search: ``python train.py --env maze --novelty lstm``.

The entry point; the CLI lives in ``nsjax.cli.train`` (``python -m nsjax.cli.train`` is the
same program).
"""

import sys

from nsjax.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
