"""Training curves of a run: ``python scripts/plot.py run=runs/NAME [out=DIR]``.

Writes ``episode_reward.png`` (mean episode reward per robot against environment steps, the
paper's Fig. 4/5), ``success_rate.png`` (with curriculum stage boundaries) and
``reward_terms.png`` into ``out`` (default ``runs/NAME/plots``).
"""

import sys
from pathlib import Path

from mrta.config import ConfigError, cli_args, parse_overrides


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        kv = parse_overrides(args)
        unknown = sorted(set(kv) - {"run", "out"})
        if unknown:
            raise ConfigError(f"unknown argument {unknown[0]!r} (allowed: run, out)")
        if "run" not in kv:
            raise ConfigError("run=runs/NAME is required")
        run = Path(str(kv["run"]))
        from mrta.eval.pictures import plot_run

        written = plot_run(run, Path(str(kv.get("out", run / "plots"))))
    except (ConfigError, FileNotFoundError) as e:
        print(f"plot: error: {e}", file=sys.stderr)
        return 2
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
