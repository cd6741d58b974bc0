"""Export parity: TorchScript (torch.jit.load) and ONNX (onnxruntime) act like the actor."""

from __future__ import annotations

import json

import numpy as np
import onnx
import onnxruntime as ort
import pytest
import torch

from app.learner import export
from app.learner.networks import Actor
from app.learner.policy import PolicyError, load_policy, model_card, save_actor


@pytest.fixture(params=[("angle", True), ("sincos", True), ("angle", False)])
def actor_file(tmp_path, request):
    """An actor file for each heading input, and one blind to the previous action: each must
    export and load alike."""
    heading, previous_action = request.param
    torch.manual_seed(0)
    actor = Actor(32, heading_input=heading, previous_action=previous_action)
    card = model_card(
        hidden=32,
        heading_input=heading,
        previous_action=previous_action,
        world="cluttered",
        steps=1234,
        run_id=7,
        preset="ddpgfd",
        eval_results={"arrivals": 3, "missions": 4},
    )
    path = tmp_path / "step-00001234" / "actor.pt"
    path.parent.mkdir()
    save_actor(path, actor, card)
    return path, actor


def test_policy_loads_file_or_directory_and_acts(actor_file):
    path, actor = actor_file
    obs = np.random.default_rng(0).random(28, dtype=np.float32)
    for where in (path, path.parent):
        policy = load_policy(where)
        np.testing.assert_allclose(
            policy.act(obs), actor(torch.from_numpy(obs)[None])[0].detach().numpy(), rtol=1e-6
        )
    assert policy.card["world"] == "cluttered" and policy.card["steps"] == 1234
    assert policy.card["layout"]["obs_dim"] == 28
    assert policy.card["action_scaling"]["v_max_m_s"] == pytest.approx(0.26)
    with pytest.raises(PolicyError, match="28 finite"):
        policy.act(np.zeros(27))


def test_not_an_actor_file_is_refused(tmp_path):
    bad = tmp_path / "x.pt"
    bad.write_bytes(b"not torch")
    with pytest.raises(PolicyError):
        load_policy(bad)
    torch.save({"format": "other"}, bad)
    with pytest.raises(PolicyError, match="not a navcoach actor"):
        load_policy(bad)
    with pytest.raises(PolicyError, match="no actor file"):
        load_policy(tmp_path / "missing")


def test_a_card_without_heading_input_loads_as_the_angle_and_an_unknown_one_is_refused(tmp_path):
    card = model_card(hidden=8, world="cluttered", steps=1, run_id=None, preset=None)
    old = {k: v for k, v in card.items() if k != "heading_input"}  # a file from before it
    save_actor(tmp_path / "old.pt", Actor(8), old)
    assert load_policy(tmp_path / "old.pt").actor.input.heading == "angle"
    assert load_policy(tmp_path / "old.pt").actor.input.previous_action  # older: it saw it
    save_actor(tmp_path / "bad.pt", Actor(8), {**card, "heading_input": "polar"})
    with pytest.raises(PolicyError, match="unknown heading input 'polar'"):
        load_policy(tmp_path / "bad.pt")


def test_torchscript_and_onnx_give_the_same_actions(actor_file, tmp_path, capsys):
    path, actor = actor_file
    out = tmp_path / "export"
    rc = export.run(type("Args", (), {"checkpoint": path, "out": out})())
    assert rc == 0
    obs = np.random.default_rng(1).random((64, 28), dtype=np.float32)
    with torch.no_grad():
        expected = actor(torch.from_numpy(obs)).numpy()

    extra = {export.CARD_FILE: ""}
    scripted = torch.jit.load(str(out / export.TORCHSCRIPT_FILE), _extra_files=extra)
    np.testing.assert_allclose(
        scripted(torch.from_numpy(obs)).detach().numpy(), expected, rtol=1e-5, atol=1e-6
    )
    assert json.loads(extra[export.CARD_FILE])["steps"] == 1234

    session = ort.InferenceSession(str(out / export.ONNX_FILE), providers=["CPUExecutionProvider"])
    (onnx_out,) = session.run(None, {"obs": obs})
    np.testing.assert_allclose(onnx_out, expected, rtol=1e-5, atol=1e-6)
    props = {p.key: p.value for p in onnx.load(str(out / export.ONNX_FILE)).metadata_props}
    assert json.loads(props[export.CARD_KEY])["world"] == "cluttered"

    card = json.loads((out / export.CARD_FILE).read_text())
    assert card["eval_results"] == {"arrivals": 3, "missions": 4}
    assert card["layout"]["version"] and card["action_scaling"]["w_max_rad_s"] == 1.0


def test_single_format_export_for_the_server(actor_file, tmp_path):
    path, _ = actor_file
    target = tmp_path / "a.state_dict.pt"
    export.export_actor(path, target, "state_dict")
    assert "state_dict" in torch.load(target, weights_only=True)
    with pytest.raises(ValueError, match="format"):
        export.export_actor(path, tmp_path / "x", "tflite")
