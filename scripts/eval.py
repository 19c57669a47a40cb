"""Evaluate a checkpoint or a baseline: ``python scripts/eval.py policy=hungarian episodes=100 out=DIR``."""

import signal
import sys


def _interrupted(signum, frame):  # mrta.config.sigterm_as_interrupt, before anything is imported
    raise KeyboardInterrupt(signal.Signals(signum).name)


if __name__ == "__main__":
    # Ctrl-C or SIGTERM while torch is still importing ends as it does mid-run: one line, exit 130
    signal.signal(signal.SIGTERM, _interrupted)
    try:
        from mrta.config import held_interrupts

        with held_interrupts():  # torch imports here
            from mrta.eval.cli import main
    except KeyboardInterrupt:
        print("eval: interrupted: no report.json written", file=sys.stderr)
        sys.exit(130)
    sys.exit(main())
