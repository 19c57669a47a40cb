"""Train the multi-robot policy with PPO: ``python scripts/train.py preset=smoke exp_name=NAME``."""

import signal
import sys


def _interrupted(signum, frame):  # mrta.config.sigterm_as_interrupt, before anything is imported
    raise KeyboardInterrupt(signal.Signals(signum).name)


if __name__ == "__main__":
    # Ctrl-C or SIGTERM while torch is still importing: one line, exit 130
    signal.signal(signal.SIGTERM, _interrupted)
    try:
        from mrta.train.cli import main
    except KeyboardInterrupt:
        print("mrta-train: interrupted while starting: no iteration ran", file=sys.stderr)
        sys.exit(130)
    sys.exit(main())
