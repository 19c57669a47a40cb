"""A run's random streams: Python's, NumPy's and torch's global generators, owned by one object.

Training draws from the global generators (the network's initial weights, the collector's
action samples, the minibatch permutations), as CleanRL and TorchRL's scripts do. A
``RandomStreams`` seeds them for its owner without leaving them switched for the rest of the
process: inside ``with streams:`` the generators run the owner's stream, and on exit the
owner's state is kept and the caller's put back. A run is then reproducible from its seed
whatever the process drew before, between or after its calls.
"""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import torch


def _capture(cuda: bool) -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if cuda:
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _install(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state:
        torch.cuda.set_rng_state_all(state["cuda"])


class RandomStreams:
    """The global generators' state for one owner, seeded with ``seed`` (``cuda``: the CUDA
    generators too). Re-entrant: only the outermost ``with`` swaps states."""

    def __init__(self, seed: int, *, cuda: bool = False) -> None:
        self._cuda = cuda
        self._depth = 0
        caller = _capture(cuda)
        random.seed(seed)
        np.random.seed(seed % 2**32)
        torch.manual_seed(seed)
        self._own = _capture(cuda)
        _install(caller)

    def __enter__(self) -> RandomStreams:
        if self._depth == 0:
            self._caller = _capture(self._cuda)
            _install(self._own)
        self._depth += 1
        return self

    def __exit__(self, *exc) -> None:
        self._depth -= 1
        if self._depth == 0:
            self._own = _capture(self._cuda)
            _install(self._caller)
            del self._caller

    def _current(self) -> dict[str, Any]:
        return _capture(self._cuda) if self._depth else self._own

    def state_dict(self) -> dict[str, torch.Tensor]:
        """The stream's state as tensors (a checkpoint's ``rng``): torch's generator state,
        NumPy's Mersenne-Twister key and Python's, as int64."""
        s = self._current()
        return {"torch": s["torch"].clone(), "numpy": torch.from_numpy(s["numpy"][1].astype(np.int64)),
                "python": torch.tensor(s["python"][1], dtype=torch.int64)}

    def load_state_dict(self, state: dict[str, torch.Tensor]) -> None:
        """Continue from ``state_dict()``'s output. Checkpoints hold the generators' keys only:
        NumPy's position in its key and Python's cached Gaussian are the current stream's."""
        s = dict(self._current())
        s["torch"] = state["torch"]
        np_state = s["numpy"]
        s["numpy"] = (np_state[0], state["numpy"].numpy().astype(np.uint32), *np_state[2:])
        py = s["python"]
        s["python"] = (py[0], tuple(int(x) for x in state["python"]), py[2])
        if self._depth:
            _install(s)
        else:
            self._own = s
