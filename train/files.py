"""Reading policy files and checkpoints without running anything they contain.

Policies are the files people download and share, so they are read with
``torch.load(weights_only=True)``: tensors, dicts, lists, numbers and strings only. A file
that holds anything else (a pickled callable, a class instance) is refused before any of it
runs. Every problem (missing, empty, truncated, not a torch file, the wrong kind of file)
becomes one :class:`FileFormatError` naming the file and what is wrong.
"""

from __future__ import annotations

import pickle
import zipfile
from pathlib import Path

import torch


class FileFormatError(ValueError):
    """A policy file or checkpoint that cannot be used; the message names the file."""


# what each kind of file must hold at its top level
REQUIRED = {
    "policy": ("actor", "args", "config"),
    "checkpoint": ("loss", "optim", "env_rng", "torch_rng", "iteration", "log", "args"),
}


def log_of(policy: str | Path) -> Path:
    """The training log that goes with a policy file: ``<name>.log.csv`` beside a sweep's
    ``<name>.pt``, ``log.csv`` beside a run's own ``policy.pt``."""
    policy = Path(policy)
    if policy.name == "policy.pt":
        return policy.with_name("log.csv")
    return policy.with_suffix(".log.csv")


def load(path: str | Path, kind: str) -> dict:
    """The dict saved in ``path``, a ``"policy"`` (``policy.pt``) or a ``"checkpoint"``
    (``checkpoint.pt``) of ``train.mappo``, loaded on the CPU without unpickling code."""
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{kind} file {str(path)!r} not found")
    try:
        saved = torch.load(path, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as err:
        # weights_only refuses globals it does not know: the file wants to run code
        reason = str(err).strip().splitlines()
        detail = next((line for line in reason if "Unsupported global" in line), reason[0])
        raise FileFormatError(
            f"{kind} file {str(path)!r} holds objects other than tensors, numbers and "
            f"strings, refused without loading them ({detail.strip()})") from None
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, KeyError,
            IndexError, TypeError) as err:
        first = (str(err).strip().splitlines() or [type(err).__name__])[0]
        raise FileFormatError(f"{kind} file {str(path)!r} is not a file saved by "
                              f"train.mappo ({first})") from None
    if not isinstance(saved, dict):
        raise FileFormatError(f"{kind} file {str(path)!r} holds a {type(saved).__name__}, "
                              f"not the dict train.mappo saves")
    missing = [k for k in REQUIRED[kind] if k not in saved]
    if missing:
        raise FileFormatError(f"{kind} file {str(path)!r} lacks {', '.join(map(repr, missing))}: "
                              f"not a {kind} of train.mappo")
    if not isinstance(saved["args"], dict):
        raise FileFormatError(f"{kind} file {str(path)!r}: 'args' is not a dict")
    return saved


def tensors(state: dict) -> dict:
    """The tensors of a state dict, without the metadata (a batch size, a device) that
    tensordict 0.11 keeps in it and 0.14 does not, so that files move between the two."""
    return {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}


def load_into(module, saved: dict, path: str | Path, what: str) -> None:
    """Load the saved state dict ``saved`` into ``module`` after :func:`check_fits`. Its
    tensors are loaded; the module's own metadata entries (if its tensordict version has
    any) complete it, whichever version wrote the file."""
    own = module.state_dict()
    check_fits(saved, own, path, what)
    metadata = {k: v for k, v in own.items() if not isinstance(v, torch.Tensor)}
    module.load_state_dict({**metadata, **tensors(saved)})


def check_fits(saved: dict, expected: dict, path: str | Path, what: str) -> None:
    """Refuse a saved state dict whose tensors' names or shapes differ from the module's:
    some modules would otherwise broadcast a wrong-shaped tensor into their parameters.
    Entries that are not tensors (tensordict's metadata) are left out on both sides."""
    if not isinstance(saved, dict):
        raise FileFormatError(f"file {str(path)!r}: {what} is not a dict of tensors")
    saved, expected = tensors(saved), tensors(expected)
    missing, extra = sorted(set(expected) - set(saved)), sorted(set(saved) - set(expected))
    if missing or extra:
        raise FileFormatError(f"file {str(path)!r}: {what} does not fit these networks "
                              f"(missing {missing[:3]}, unexpected {extra[:3]})")
    for name, tensor in expected.items():
        value = saved[name]
        if value.shape != tensor.shape:
            raise FileFormatError(f"file {str(path)!r}: {what} {name!r} has shape "
                                  f"{tuple(value.shape)}, these networks need {tuple(tensor.shape)}")
