"""Export one robot's actor: ``python scripts/export.py checkpoint=PATH format=torchscript|onnx out=FILE``."""

import sys

from mrta.eval.export import main

if __name__ == "__main__":
    sys.exit(main())
