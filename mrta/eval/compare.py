"""``python scripts/compare.py a=eval/learned b=eval/hl``: two evaluations on the same episodes, paired.

Reads each directory's ``episodes.jsonl`` (written by ``scripts/eval.py``), matches episodes by
index and layout seed (two runs of the same ``seed`` and ``episodes`` hold the same episodes),
and prints: success of each and the paired difference ``a - b`` with a 95% bootstrap interval
over episodes; on the episodes both succeed in, the makespan ratio ``mean(a) / mean(b)`` with
its paired bootstrap interval, and the same ratio split by allocation: on the episodes that end
with every goal claimed by the same robot in both runs and on the others, with each run's mean
time of its first, second, ... goal claim (where the makespan goes: driving or allocation).
Two evaluation directories whose ``report.json`` name different tasks (scenario, curriculum
stage, goal protocol) are refused: their episodes share seeds, not layouts.
Exit status 2 on a missing file, a record that is not an episode's, or episodes that do not match; 141 (a shell's SIGPIPE status) when
the reader of stdout closes it first (``| head``), without a traceback.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mrta.config import ConfigError, build, cli_args, parse_overrides, print_result
from mrta.eval.metrics import bootstrap_ci


@dataclass(frozen=True)
class CompareConfig:
    a: str
    """An evaluation directory (its episodes.jsonl) or a .jsonl file."""
    b: str
    """The other one, on the same seed and episodes; differences and ratios are a against b."""


def read_episodes(run: str | Path) -> list[dict[str, Any]]:
    """The records of ``run/episodes.jsonl`` (or of the ``.jsonl`` file ``run`` itself)."""
    path = Path(run)
    if path.is_dir():
        path = path / "episodes.jsonl"
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, not the episode records of scripts/eval.py")
    if not path.is_file():
        raise ConfigError(f"{path}: no such file (run scripts/eval.py with out={run} first)")
    try:
        records = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: line {e.lineno}: not JSON ({e.msg})") from None
    if not records:
        raise ConfigError(f"{path}: no episode records")
    for n, r in enumerate(records, 1):
        missing = [k for k in RECORD_KEYS if k not in r] if isinstance(r, dict) else list(RECORD_KEYS)
        if missing:
            raise ConfigError(f"{path}: record {n} is not an episode record of scripts/eval.py (no {missing[0]!r})")
    return records


RECORD_KEYS = ("index", "layout_seed", "success", "makespan")
"""What a paired comparison needs of each episode record (allocations and claim times where present)."""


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
    rng = np.random.default_rng(seed)  # one stream for every interval below, in this order
    diff_ci = bootstrap_ci(sa - sb, resamples=resamples, rng=rng)
    both = [k for k in keys if ka[k]["success"] and kb[k]["success"]]
    out: dict[str, Any] = {
        "episodes": len(keys),
        "success_a": float(sa.mean()),
        "success_b": float(sb.mean()),
        "success_diff": float((sa - sb).mean()),
        "success_diff_ci95": list(diff_ci),
        "both_succeeded": len(both),
        "makespan_a": None, "makespan_b": None, "makespan_ratio": None, "makespan_ratio_ci95": None,
    }
    if both:
        ratio, ci = makespan_ratio(ka, kb, both, rng, resamples)
        out.update(makespan_a=float(np.mean([ka[k]["makespan"] for k in both])),
                   makespan_b=float(np.mean([kb[k]["makespan"] for k in both])), makespan_ratio=ratio, makespan_ratio_ci95=ci)
    if both and all("claimed_goal" in r and "arrival_time" in r for r in (*ka.values(), *kb.values())):
        out.update(by_allocation(ka, kb, both, rng, resamples))
    return out


def makespan_ratio(ka: dict, kb: dict, keys: list, rng: np.random.Generator, resamples: int) -> tuple[float | None, list | None]:
    """``mean(a) / mean(b)`` of the makespans of the episodes ``keys`` and its paired 95% bootstrap
    interval; None for no episodes."""
    if not keys:
        return None, None
    ma = np.array([ka[k]["makespan"] for k in keys])
    mb = np.array([kb[k]["makespan"] for k in keys])
    j = rng.integers(0, len(keys), size=(resamples, len(keys)))
    ratios = ma[j].mean(1) / mb[j].mean(1)
    return float(ma.mean() / mb.mean()), [float(x) for x in np.quantile(ratios, [0.025, 0.975])]


def by_allocation(ka: dict, kb: dict, both: list, rng: np.random.Generator, resamples: int) -> dict[str, Any]:
    """On the episodes ``both`` runs succeed in: how many end with the same robot on every goal,
    the makespan ratio on those and on the rest, and each run's mean time of its k-th goal claim."""
    same = [k for k in both if ka[k]["claimed_goal"] == kb[k]["claimed_goal"]]
    other = [k for k in both if ka[k]["claimed_goal"] != kb[k]["claimed_goal"]]
    out: dict[str, Any] = {"same_allocation": len(same)}
    for name, keys in (("same_allocation", same), ("other_allocation", other)):
        out[f"makespan_ratio_{name}"], out[f"makespan_ratio_{name}_ci95"] = makespan_ratio(ka, kb, keys, rng, resamples)
    for name, runs in (("a", ka), ("b", kb)):
        claims = [sorted(t for t in runs[k]["arrival_time"] if t is not None) for k in both]
        ranks = max(len(c) for c in claims)
        out[f"claim_times_{name}"] = [float(np.mean([c[i] for c in claims if len(c) > i])) for i in range(ranks)]
    return out


TASK_KEYS = ("scenario", "stage", "curriculum", "protocol")
"""What two evaluations must share to meet the same episodes (besides seed and episode count,
which the records' layout seeds show): the scenario and its stage, and the goal protocol."""


def same_task(a: str | Path, b: str | Path) -> None:
    """``ConfigError`` where both runs are evaluation directories whose ``report.json`` names a
    different task (a bare ``.jsonl`` carries no configuration: nothing to check)."""
    configs = []
    for run in (a, b):
        report = Path(run) / "report.json"
        if not report.is_file():
            return
        try:
            config = json.loads(report.read_text()).get("config")
        except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
            config = None
        if not isinstance(config, dict):
            raise ConfigError(f"{report}: not a report of scripts/eval.py")
        configs.append(config)
    for key in TASK_KEYS:
        va, vb = (c.get(key) for c in configs)
        if key == "curriculum" and not (configs[0].get("stage") or configs[1].get("stage")):
            continue  # a curriculum matters through its stage only
        if key in ("scenario", "curriculum") and isinstance(va, str) and isinstance(vb, str):  # `full`, .../full.yaml
            va, vb = Path(va).stem, Path(vb).stem
        if va != vb:
            raise ConfigError(f"the runs evaluate different tasks ({key}: {va!r} in a, {vb!r} in b): their episodes do not pair")


def main(argv: list[str] | None = None) -> int:
    args = cli_args(argv, __doc__)
    if args is None:
        return 0
    try:
        cfg = build(CompareConfig, {k: str(v) for k, v in parse_overrides(args).items()})  # paths, whatever YAML reads
        same_task(cfg.a, cfg.b)
        result = paired(read_episodes(cfg.a), read_episodes(cfg.b))
    except ConfigError as e:
        print(f"compare: error: {e}", file=sys.stderr)
        return 2
    return print_result(json.dumps({"a": cfg.a, "b": cfg.b, **result}, indent=2))


if __name__ == "__main__":
    sys.exit(main())
