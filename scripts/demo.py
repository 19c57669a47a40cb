"""``make demo``: the shipped policy on 100 full-task episodes, with pictures.

    python scripts/demo.py [out=demo] [episodes=100] [seed=12345]

Writes ``<out>/report.md``, ``report.json``, ``episodes.jsonl``, ``trajectory_0.png`` and
``episode.gif`` (``scripts/eval.py`` with the shipped ``pretrained/mrta_full_task.pt``) and
prints the table. Running it again replaces the previous demo output (the directory is marked
as one); a directory at ``out`` that a demo did not write is left alone (exit 2).
"""

import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from mrta.config import ConfigError, Seed, build, cli_args, parse_overrides
from mrta.eval.cli import main as eval_main

ROOT = Path(__file__).resolve().parents[1]
MARK = ".mrta-demo"


@dataclass(frozen=True)
class DemoConfig:
    out: str = "demo"
    """Directory for the report and pictures (replaced on the next demo run)."""
    episodes: int = 100
    """Full-task episodes."""
    seed: Seed = 12345
    """Seeds the layouts (12345: the comparison set of docs/results.md)."""


def main(argv=None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        opts = parse_overrides(args)
        if "out" in opts:
            opts["out"] = str(opts["out"])  # a path YAML reads as a number or a date
        cfg = build(DemoConfig, opts)
        if cfg.episodes < 1:
            raise ConfigError(f"episodes must be >= 1, got {cfg.episodes}")
        out = Path(cfg.out)
        if out.exists() and not (out / MARK).is_file():
            raise ConfigError(f"out={out} exists and was not written by a demo: choose another out=")
        previous = out.with_name(out.name + ".previous")  # the last demo's output while this one runs
        if previous.exists() and not (previous / MARK).is_file():
            raise ConfigError(f"{previous} exists and was not written by a demo: move it away or choose another out=")
    except ConfigError as e:
        print(f"demo: error: {e}", file=sys.stderr)
        return 2
    shutil.rmtree(previous, ignore_errors=True)
    if out.exists():
        print(f"replacing the previous demo output in {out}/")
        out.replace(previous)  # put back if this run fails
    code = eval_main([f"checkpoint={ROOT / 'pretrained' / 'mrta_full_task.pt'}", f"episodes={cfg.episodes}",
                      f"seed={cfg.seed}", f"out={out}", "plot_episodes=1", "gif_episodes=1", "progress_bar=false"])
    if code != 0:
        shutil.rmtree(out, ignore_errors=True)
        if previous.exists():
            previous.replace(out)
        return code
    (out / MARK).write_text("written by scripts/demo.py; the next demo run replaces this directory\n")
    shutil.rmtree(previous, ignore_errors=True)
    files = sorted(p.name for p in out.iterdir() if p.name != MARK)
    print(f"demo: {cfg.episodes} full-task episodes (seed {cfg.seed}) of pretrained/mrta_full_task.pt; "
          f"files in {out}/: {', '.join(files)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
