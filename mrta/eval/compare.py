"""``python scripts/compare.py a=eval/learned b=eval/hl``: two evaluations on the same episodes, paired.

Reads each directory's ``episodes.jsonl`` (written by ``scripts/eval.py``), matches episodes by
index and layout seed (two runs of the same ``seed`` and ``episodes`` hold the same episodes),
and prints: success of each and the paired difference ``a - b`` with a 95% bootstrap interval
over episodes; on the episodes both succeed in, the makespan ratio ``mean(a) / mean(b)`` with
its paired bootstrap interval. Exit status 2 on a missing file or episodes that do not match.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from mrta.config import ConfigError, cli_args
from mrta.train.config import parse_overrides


def read_episodes(run: str | Path) -> list[dict[str, Any]]:
    """The records of ``run/episodes.jsonl`` (or of the ``.jsonl`` file ``run`` itself)."""
    path = Path(run)
    if path.is_dir():
        path = path / "episodes.jsonl"
    if not path.is_file():
        raise ConfigError(f"{path}: no such file (run scripts/eval.py with out={run} first)")
    try:
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: line {e.lineno}: not JSON ({e.msg})") from None


def paired(a: list[dict[str, Any]], b: list[dict[str, Any]], *, resamples: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Paired success and makespan of two evaluations of the same episodes."""
    ka = {(r["index"], r["layout_seed"]): r for r in a}
    kb = {(r["index"], r["layout_seed"]): r for r in b}
    if ka.keys() != kb.keys():
        raise ConfigError(f"the runs hold different episodes ({len(ka.keys() - kb.keys())} only in a, "
                          f"{len(kb.keys() - ka.keys())} only in b): evaluate both with the same seed and episodes")
    keys = sorted(ka)
    sa = np.array([ka[k]["success"] for k in keys], dtype=float)
    sb = np.array([kb[k]["success"] for k in keys], dtype=float)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(keys), size=(resamples, len(keys)))
    diff = (sa - sb)[idx].mean(1)
    both = [k for k in keys if ka[k]["success"] and kb[k]["success"]]
    out: dict[str, Any] = {
        "episodes": len(keys),
        "success_a": float(sa.mean()),
        "success_b": float(sb.mean()),
        "success_diff": float((sa - sb).mean()),
        "success_diff_ci95": [float(x) for x in np.quantile(diff, [0.025, 0.975])],
        "both_succeeded": len(both),
        "makespan_a": None, "makespan_b": None, "makespan_ratio": None, "makespan_ratio_ci95": None,
    }
    if both:
        ma = np.array([ka[k]["makespan"] for k in both])
        mb = np.array([kb[k]["makespan"] for k in both])
        j = rng.integers(0, len(both), size=(resamples, len(both)))
        ratios = ma[j].mean(1) / mb[j].mean(1)
        out.update(makespan_a=float(ma.mean()), makespan_b=float(mb.mean()), makespan_ratio=float(ma.mean() / mb.mean()),
                   makespan_ratio_ci95=[float(x) for x in np.quantile(ratios, [0.025, 0.975])])
    return out


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        flat = parse_overrides(args)
        unknown = sorted(set(flat) - {"a", "b"})
        if unknown or not {"a", "b"} <= set(flat):
            raise ConfigError(f"usage: compare a=DIR b=DIR (got {sorted(flat)})")
        result = paired(read_episodes(flat["a"]), read_episodes(flat["b"]))
    except ConfigError as e:
        print(f"compare: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"a": str(flat["a"]), "b": str(flat["b"]), **result}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
