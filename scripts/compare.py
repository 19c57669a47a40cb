"""Compare two evaluations on the same episodes: ``python scripts/compare.py a=eval/learned b=eval/hl``."""

import sys

from mrta.eval.compare import main

if __name__ == "__main__":
    sys.exit(main())
