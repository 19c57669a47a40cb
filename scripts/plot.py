"""Training curves of a run: ``python scripts/plot.py run=runs/NAME [out=DIR]``.

Writes ``episode_reward.png`` (mean episode reward per robot against environment steps, the
paper's Fig. 4/5), ``success_rate.png`` (with curriculum stage boundaries) and
``reward_terms.png`` into ``out`` (default ``runs/NAME/plots``), replacing the plots an earlier
call wrote there; the run's logs are only read.
"""

import sys
from dataclasses import dataclass
from pathlib import Path

from mrta.config import ConfigError, build, cli_args, new_output, parse_overrides


@dataclass(frozen=True)
class PlotConfig:
    run: str
    """The run directory (runs/NAME), whose logs/ are plotted."""
    out: str = ""
    """Directory for the PNGs (empty: runs/NAME/plots); earlier PNGs of the same names are replaced."""


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(PlotConfig, {k: str(v) for k, v in parse_overrides(args).items()})  # paths, whatever YAML reads
        run = Path(cfg.run)
        from mrta.eval.pictures import plot_run

        written = plot_run(run, new_output("out", cfg.out or run / "plots", directory=True))
    except (ConfigError, FileNotFoundError) as e:
        print(f"plot: error: {e}", file=sys.stderr)
        return 2
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
