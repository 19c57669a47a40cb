"""The commands the policy would send, from a recorded bag: ``python scripts/replay_bag.py bag=IN policy=ACTOR.onnx out=OUT``."""

import sys

from mrta.deploy.bags import main

if __name__ == "__main__":
    sys.exit(main())
