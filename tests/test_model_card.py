"""The model card's training lines are ``make reproduce``'s: the same ``scripts/train.py``
arguments step by step, apart from ``exp_name`` and ``init_from``, and the Makefile's steps
chain (each step starts from the run directory the step before writes)."""

import re
import shlex
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STEPS = ("curriculum", "finetune", "assignment")


def makefile_steps() -> dict[str, list[str]]:
    """Each step's ``scripts/train.py`` arguments in the Makefile."""
    text = (ROOT / "Makefile").read_text().replace("\\\n", " ")
    out = {}
    for step in STEPS:
        m = re.search(rf"^{step}:.*\n\t\$\(PY\) scripts/train\.py (.*)$", text, flags=re.M)
        assert m, f"no scripts/train.py line under the Makefile's {step} target"
        out[step] = shlex.split(m.group(1))
    return out


def card_steps() -> list[list[str]]:
    """The ``scripts/train.py`` arguments of the model card's training block, in order."""
    text = (ROOT / "pretrained" / "README.md").read_text()
    block = re.search(r"## How it was trained.*?```bash\n(.*?)```", text, flags=re.S)
    assert block, "no bash block under the model card's 'How it was trained'"
    lines = block.group(1).replace("\\\n", " ").strip().splitlines()
    return [shlex.split(line.split("scripts/train.py", 1)[1]) for line in lines]


def without(args: list[str], *keys: str) -> list[str]:
    return [a for a in args if a.split("=", 1)[0] not in keys]


def value(args: list[str], key: str) -> str:
    found = [a.split("=", 1)[1] for a in args if a.startswith(key + "=")]
    assert len(found) == 1, (key, args)
    return found[0]


def test_model_card_lines_are_the_makefile_steps():
    make, card = makefile_steps(), card_steps()
    assert len(card) == len(STEPS)
    for step, args in zip(STEPS, card, strict=True):
        assert without(args, "exp_name", "init_from") == without(make[step], "exp_name", "init_from"), step


def test_steps_chain():
    for steps in (list(makefile_steps().values()), card_steps()):
        for before, args in zip(steps, steps[1:], strict=False):
            assert value(args, "init_from") == f"runs/{value(before, 'exp_name')}/checkpoints/best.pt"
