"""Evaluate a checkpoint or a baseline: ``python scripts/eval.py policy=hungarian episodes=100 out=DIR``."""

import sys

from mrta.eval.cli import main

if __name__ == "__main__":
    sys.exit(main())
