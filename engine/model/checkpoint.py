"""Model files: the shippable weights (`model.pt`) and training checkpoints (`ckpt.pt`).

A leaf of engine.model: the generator loads through it and the trainer saves through it, and
neither imports the other. torch is imported only when a file is read or written, so callers
catch `ModelFileError` without loading torch.
"""

from __future__ import annotations

from pathlib import Path

from engine.atomic import atomic_open

__all__ = ["FORMAT", "ModelFileError", "atomic_save", "load_model", "save_model"]

FORMAT = "smoothsynth-mechtransformer-1"


class ModelFileError(ValueError):
    """A file that exists but is not a smoothsynth model; the message is one line naming it."""


def atomic_save(obj, path: Path):
    """torch.save `obj` to `path` through a temporary file and a rename."""
    import torch

    with atomic_open(path, "wb") as fh:
        torch.save(obj, fh)


def save_model(model, path, record: dict | None = None):
    """Write the shippable file of a MechTransformer: float32 weights, config (plain dict),
    training record."""
    import torch

    state = {k: v.detach().to("cpu", torch.float32).clone() for k, v in model.state_dict().items()}
    atomic_save({"format": FORMAT, "config": model.config.to_dict(), "state_dict": state,
                  "record": dict(record or {})}, Path(path))


def load_model(path):
    """A `model.pt` (or a training `ckpt.pt`) -> MechTransformer in eval mode on the CPU; its
    training record (if any) is `model.record`. FileNotFoundError for a missing file,
    ModelFileError for anything else that is not a model (torch and pickle errors included)."""
    import torch

    from engine.model.network import MechTransformer, ModelConfig

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
        state = obj.get("state_dict", obj.get("model")) if isinstance(obj, dict) else None
        if state is None or "config" not in obj:
            raise ValueError("no model state or config")
        model = MechTransformer(ModelConfig.from_dict(obj["config"]))
        model.load_state_dict(state)
    except Exception as exc:  # torch / pickle / shape errors of any kind
        text = str(exc)
        first = text.split(". ")[0].splitlines()[0][:120] if text else ""
        raise ModelFileError(f"{path}: not a smoothsynth model file "
                             f"({type(exc).__name__}: {first})") from None
    model.record = obj.get("record", {})
    return model.eval()
