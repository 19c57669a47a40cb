"""Torch vs pymunk backend agreement: ``python scripts/sim_parity.py scenario=full num_envs=16 steps=100``
(see ``mrta.eval.parity``)."""

import sys

from mrta.eval.parity import main

if __name__ == "__main__":
    sys.exit(main())
