"""A trained model on disk: ``model.pt`` (tensors only) and ``model.json`` (its model card).

``model.pt`` is a flat ``{name: tensor}`` state dict, loadable with
``torch.load(path, weights_only=True)``; everything else (configuration,
persons, dataset hash, losses, figures) is in the JSON card. A missing,
corrupted or incompatible file raises :class:`harness.errors.DataError`
naming the file and what is wrong.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from harness.errors import DataError

SCHEMA = "sctest.lord/1"
WEIGHTS = "model.pt"
CARD = "model.json"


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write JSON atomically (temporary file, then rename)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=_default) + "\n")
    os.replace(tmp, path)


def _default(o: Any) -> Any:
    import numpy as np

    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def save_model(model: Any, card: dict[str, Any], out: str | Path) -> Path:
    """Write ``OUT/model.pt`` and ``OUT/model.json`` (the card last); returns the directory."""
    import torch

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    tmp = out / (WEIGHTS + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, out / WEIGHTS)
    save_card(card, out)
    return out


def save_card(card: dict[str, Any], out: str | Path) -> Path:
    """Write ``OUT/model.json`` alone (a card whose weights are already there); returns its path."""
    path = Path(out) / CARD
    write_json(path, {"schema": SCHEMA, **card})
    return path


def read_card(path: str | Path) -> dict[str, Any]:
    """The model card of a model directory."""
    p = Path(path)
    p = p / CARD if p.is_dir() else p
    if not p.exists():
        raise DataError(f"{p}: no model card (expected a directory made by `sctest train lord`)")
    try:
        card = json.loads(p.read_text())
    except json.JSONDecodeError as e:
        raise DataError(f"{p}:{e.lineno}: malformed model card JSON ({e.msg})") from None
    if not isinstance(card, dict) or card.get("schema") != SCHEMA:
        got = card.get("schema") if isinstance(card, dict) else type(card).__name__
        raise DataError(f"{p}: model card schema {got!r} is not {SCHEMA!r}")
    for key in ("config", "persons"):
        if key not in card:
            raise DataError(f"{p}: model card has no {key!r}")
    return card


def load_model(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """Load ``(LordModel in eval mode, card)`` from a model directory.

    Raises:
        DataError: a missing, corrupted or incompatible ``model.pt`` or ``model.json``.
    """
    import torch
    from pydantic import ValidationError

    from style_models.lord.config import LordConfig
    from style_models.lord.nets import LordModel

    d = Path(path)
    if not d.is_dir():
        raise DataError(f"{d}: no such model directory")
    card = read_card(d)
    try:
        cfg = LordConfig.model_validate(card["config"])
    except ValidationError as e:
        err = e.errors(include_url=False)[0]
        raise DataError(
            f"{d / CARD}: config.{'.'.join(map(str, err['loc']))}: {err['msg']} (incompatible model card)"
        ) from None
    wfile = d / WEIGHTS
    if not wfile.exists():
        raise DataError(f"{wfile}: no weights file next to the model card")
    try:
        state = torch.load(wfile, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for a bad file
        raise DataError(f"{wfile}: not a readable weights file ({type(e).__name__}: {e})") from None
    if not isinstance(state, dict) or not all(isinstance(v, torch.Tensor) for v in state.values()):
        raise DataError(f"{wfile}: expected a flat name -> tensor dict")
    model = LordModel(cfg, len(card["persons"]))
    want = model.state_dict()
    missing = sorted(set(want) - set(state))
    extra = sorted(set(state) - set(want))
    if missing or extra:
        raise DataError(
            f"{wfile}: incompatible with its model card: "
            + (f"missing {', '.join(missing[:5])}" if missing else "")
            + ("; " if missing and extra else "")
            + (f"unexpected {', '.join(extra[:5])}" if extra else "")
        )
    for k, v in state.items():
        if v.shape != want[k].shape:
            raise DataError(f"{wfile}: tensor {k!r} has shape {tuple(v.shape)}, the card's config gives "
                            f"{tuple(want[k].shape)}")
        if v.is_floating_point() and not torch.isfinite(v).all():
            raise DataError(f"{wfile}: tensor {k!r} holds NaN or infinite values")
    model.load_state_dict(state)
    model.eval()
    return model, card
