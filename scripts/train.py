"""Train the multi-robot policy with PPO: ``python scripts/train.py preset=smoke exp_name=NAME``."""

import signal
import sys


def _interrupted(signum, frame):
    raise KeyboardInterrupt(signal.Signals(signum).name)


if __name__ == "__main__":
    # Ctrl-C or SIGTERM while torch is still importing: one line, exit 130 (main keeps it until the trainer installs its own)
    signal.signal(signal.SIGTERM, _interrupted)
    try:
        from mrta.train.cli import main
    except KeyboardInterrupt:
        print("mrta-train: interrupted while starting: no iteration ran", file=sys.stderr)
        sys.exit(130)
    sys.exit(main())
