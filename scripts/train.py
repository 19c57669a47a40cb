"""Train the multi-robot policy with PPO: ``python scripts/train.py preset=smoke exp_name=NAME``."""

import sys

from mrta.train.cli import main

if __name__ == "__main__":
    sys.exit(main())
