"""``navcoach export --checkpoint PATH --out DIR``: the actor as TorchScript and ONNX.

Each format carries the model card inside it (TorchScript extra file ``model_card.json``,
ONNX metadata property ``model_card``) and beside it (``model_card.json``), so an exported
file never travels without its observation layout and action scaling.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import onnx
import torch

from app.learner.policy import add_checkpoint_argument, load_policy

CARD_KEY = "model_card"
TORCHSCRIPT_FILE = "actor.ts"
ONNX_FILE = "actor.onnx"
CARD_FILE = "model_card.json"
ONNX_OPSET = 17
FORMATS = ("torchscript", "onnx", "state_dict")


def configure(parser: argparse.ArgumentParser) -> None:
    add_checkpoint_argument(parser)
    parser.add_argument("--out", required=True, type=Path, help="directory for the exports")


def _card_json(card: dict) -> str:
    return json.dumps(card, indent=2, sort_keys=True, default=str)


def export_actor(source: Path, target: Path, fmt: str) -> None:
    """Write the actor of ``source`` to the file ``target`` in ``fmt`` (see ``FORMATS``)."""
    if fmt not in FORMATS:
        raise ValueError(f"export format must be one of {FORMATS}, got {fmt!r}")
    policy = load_policy(source)
    actor, card = policy.actor, policy.card
    target = Path(target)
    if fmt == "torchscript":
        with warnings.catch_warnings():
            # TorchScript is what the issue asks for; torch 2.13 flags it in favour of export
            warnings.simplefilter("ignore", DeprecationWarning)
            scripted = torch.jit.script(actor)
            torch.jit.save(scripted, str(target), _extra_files={CARD_FILE: _card_json(card)})
    elif fmt == "onnx":
        example = torch.zeros(1, card["layout"]["obs_dim"])
        with warnings.catch_warnings():
            # the TorchScript-based exporter needs no onnxscript; torch flags it as legacy
            warnings.simplefilter("ignore", DeprecationWarning)
            torch.onnx.export(
                actor,
                (example,),
                str(target),
                dynamo=False,
                opset_version=ONNX_OPSET,
                input_names=["obs"],
                output_names=["action"],
                dynamic_axes={"obs": {0: "batch"}, "action": {0: "batch"}},
            )
        model = onnx.load(str(target))
        onnx.helper.set_model_props(model, {CARD_KEY: _card_json(card)})
        onnx.save(model, str(target))
    else:
        torch.save({"state_dict": actor.state_dict(), "card": card}, target)


def export_all(source: Path, out: Path) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    paths = {
        "torchscript": out / TORCHSCRIPT_FILE,
        "onnx": out / ONNX_FILE,
        "card": out / CARD_FILE,
    }
    export_actor(source, paths["torchscript"], "torchscript")
    export_actor(source, paths["onnx"], "onnx")
    paths["card"].write_text(_card_json(load_policy(source).card) + "\n")
    return paths


def run(args: argparse.Namespace) -> int:
    for kind, path in export_all(args.checkpoint, args.out).items():
        print(f"{kind:12s} {path}")
    return 0
