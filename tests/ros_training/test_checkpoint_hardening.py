"""Issue 16 #6: checkpoint loaders refuse doctored files with a CheckpointError naming the
file (never a raw traceback, never an allocation the metadata asks for, never a pickle
run), the trainer falls back to the older intact generation, and the nodes' ``main()``
print one line and exit non-zero. Files are doctored the way a damaged disk or a hostile
writer would: content changed *and* the manifest's SHA-256 updated to match."""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import struct
import subprocess
import time
from pathlib import Path

import pytest
from test_training_units import _agent, rec

from klsac_core.agent import KLSAC
from klsac_core.errors import CheckpointError
from klsac_core.policy import ActorPolicy
from klsac_ros.training.resume import load_latest, save_generation

ROOT = Path(__file__).resolve().parents[2]


def _rewrite(ckpt: Path, name: str, data: bytes) -> None:
    """Replace ``name`` in checkpoint ``ckpt`` and make the manifest agree with it."""
    (ckpt / name).write_bytes(data)
    manifest = json.loads((ckpt / "manifest.json").read_text())
    manifest["files"][name] = {"sha256": hashlib.sha256(data).hexdigest(), "bytes": len(data)}
    (ckpt / "manifest.json").write_text(json.dumps(manifest))


class _Payload:
    """Unpickling this creates a marker file: it must never happen."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple:
        return (os.system, (f"touch {self.marker}",))


def _huge_hidden(policy_bytes: bytes) -> bytes:
    """The same safetensors blob with the actor metadata claiming 1e9-wide layers."""
    n = struct.unpack("<Q", policy_bytes[:8])[0]
    header = json.loads(policy_bytes[8:8 + n])
    actor = json.loads(header["__metadata__"]["actor"])
    actor["hidden_sizes"] = [10**9, 10**9]
    header["__metadata__"]["actor"] = json.dumps(actor)
    raw = json.dumps(header).encode()
    raw += b" " * (-len(raw) % 8)
    return struct.pack("<Q", len(raw)) + raw + policy_bytes[8 + n:]


def _saved(tmp_path: Path) -> Path:
    agent = _agent()
    for i in range(3):
        r = rec(i)
        agent.observe(r.obs, r.action, r.reward, r.next_obs, False, False)
    return agent.save(tmp_path / "ckpt")


@pytest.mark.parametrize("case", ["manifest_shape", "manifest_path", "pickle", "huge_hidden", "state_shape",
                                  "config_hidden"])
def test_doctored_checkpoints_raise_checkpoint_error_naming_the_file(tmp_path: Path, case: str) -> None:
    ckpt = _saved(tmp_path)
    marker = tmp_path / "PWNED"
    expect = {"manifest_shape": "manifest.json", "manifest_path": "manifest.json", "pickle": "optim.pt",
              "huge_hidden": "policy", "state_shape": "agent.json", "config_hidden": "hidden_sizes"}[case]
    if case == "manifest_shape":
        (ckpt / "manifest.json").write_text(json.dumps({"format": "klsac-checkpoint-v1", "files": [1, 2]}))
    elif case == "manifest_path":
        manifest = json.loads((ckpt / "manifest.json").read_text())
        manifest["files"]["../../etc/passwd"] = {"sha256": "0" * 64, "bytes": 1}
        (ckpt / "manifest.json").write_text(json.dumps(manifest))
    elif case == "pickle":
        _rewrite(ckpt, "optim.pt", pickle.dumps({"actor_optimizer": _Payload(marker)}))
    elif case == "huge_hidden":
        _rewrite(ckpt, "policy.safetensors", _huge_hidden((ckpt / "policy.safetensors").read_bytes()))
    elif case == "state_shape":
        _rewrite(ckpt, "agent.json", json.dumps([1, 2, 3]).encode())
    else:
        state = json.loads((ckpt / "agent.json").read_text())
        state["config"]["actor"]["hidden_sizes"] = [10**9, 10**9]
        _rewrite(ckpt, "agent.json", json.dumps(state).encode())
    t0 = time.perf_counter()
    with pytest.raises(CheckpointError, match=expect):
        KLSAC.load(ckpt)
    if case in ("manifest_shape", "manifest_path", "huge_hidden"):
        with pytest.raises(CheckpointError, match=expect):
            ActorPolicy.from_checkpoint(ckpt)
    assert time.perf_counter() - t0 < 10.0  # refused, not allocated
    assert not marker.exists()  # the pickle payload never ran


@pytest.mark.parametrize("case", ["manifest_shape", "pickle"])
def test_trainer_falls_back_to_the_older_intact_generation(tmp_path: Path, case: str) -> None:
    agent = _agent()
    save_generation(tmp_path, agent, {"run_id": "x", "i": 1}, keep=2)
    newest = save_generation(tmp_path, agent, {"run_id": "x", "i": 2}, keep=2)
    ckpt = newest / "agent"
    if case == "manifest_shape":
        (ckpt / "manifest.json").write_text(json.dumps({"format": "klsac-checkpoint-v1", "files": "x"}))
    else:
        _rewrite(ckpt, "optim.pt", pickle.dumps({"x": _Payload(tmp_path / "PWNED")}))
    r = load_latest(tmp_path)
    assert r is not None and r.state["i"] == 1 and r.path.name == "gen-000001"
    assert not (tmp_path / "PWNED").exists()


@pytest.mark.ros
@pytest.mark.parametrize("node", ["policy_node", "trainer_node"])
def test_nodes_print_one_line_and_exit_non_zero_on_a_doctored_checkpoint(tmp_path: Path, node: str,
                                                                         workspace: Path) -> None:
    ckpt = _saved(tmp_path)
    _rewrite(ckpt, "policy.safetensors", _huge_hidden((ckpt / "policy.safetensors").read_bytes()))
    if node == "policy_node":
        params = ["-p", f"checkpoint:={ckpt}"]
    else:  # a checkpoint dir whose only generation is doctored
        root = tmp_path / "gens"
        gen = save_generation(root, _agent(), {"run_id": "x"})
        _rewrite(gen / "agent", "optim.pt", pickle.dumps({"x": _Payload(tmp_path / "PWNED")}))
        params = ["-p", f"checkpoint_dir:={root}"]
    proc = subprocess.run([str(ROOT / "bin" / "klsac-run"), "-m", f"klsac_ros.{node}", "--ros-args", *params],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "ROS_DOMAIN_ID": "231"})
    assert proc.returncode == 2, (proc.stdout[-2000:], proc.stderr[-2000:])
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith(f"{node}: cannot start:")]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert not (tmp_path / "PWNED").exists()


# ------------------------------------------------------------------------ signing (issue 16 #10)
def test_signed_checkpoints_refuse_tampering_wrong_keys_and_unsigned(tmp_path: Path) -> None:
    """The SHA-256 manifest alone catches accidents: a doctored file with a matching hash
    loads. With a key, the HMAC catches it, and unsigned or otherwise-signed ones too."""
    from klsac_core.checkpoint import read_checkpoint, sign_checkpoint, verify_signature

    key, other = b"k" * 32, b"o" * 32
    ckpt = _saved(tmp_path)
    with pytest.raises(CheckpointError, match="not signed"):
        ActorPolicy.from_checkpoint(ckpt, key=key)
    sign_checkpoint(ckpt, key)
    ActorPolicy.from_checkpoint(ckpt, key=key)
    KLSAC.load(ckpt)  # signing changes nothing for a reader without a key
    with pytest.raises(CheckpointError, match="signature mismatch"):
        verify_signature(ckpt, other)
    # a doctored policy with a matching hash: fine without a key (that is the limit of
    # hashes), refused with it
    data = bytearray((ckpt / "policy.safetensors").read_bytes())
    data[-1] ^= 0x01
    _rewrite(ckpt, "policy.safetensors", bytes(data))
    read_checkpoint(ckpt)
    with pytest.raises(CheckpointError, match="signature mismatch"):
        ActorPolicy.from_checkpoint(ckpt, key=key)
    with pytest.raises(CheckpointError, match="at least 16"):
        sign_checkpoint(ckpt, b"short")


def test_cli_sign_verify_and_signed_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from klsac_core.cli import main

    ckpt = _saved(tmp_path)
    keyfile = tmp_path / "key"
    keyfile.write_bytes(os.urandom(32).hex().encode() + b"\n")
    assert main(["verify", "--checkpoint", str(ckpt), "--key-file", str(keyfile)]) == 2
    assert "not signed" in capsys.readouterr().err
    assert main(["sign", "--checkpoint", str(ckpt), "--key-file", str(keyfile)]) == 0
    assert main(["verify", "--checkpoint", str(ckpt), "--key-file", str(keyfile)]) == 0
    assert "signature valid" in capsys.readouterr().out
    prov = tmp_path / "prov.json"
    prov.write_text(json.dumps({"seed": 0}))
    model = tmp_path / "model"
    assert main(["export", "--checkpoint", str(ckpt), "--out", str(model), "--provenance", str(prov),
                 "--key-file", str(keyfile)]) == 0
    from klsac_core.checkpoint import load_signing_key

    ActorPolicy.from_checkpoint(model, key=load_signing_key(keyfile))
    (tmp_path / "short").write_text("abc")
    assert main(["sign", "--checkpoint", str(ckpt), "--key-file", str(tmp_path / "short")]) == 2
    assert "at least 16" in capsys.readouterr().err


def test_trainer_generations_are_signed_with_the_key(tmp_path: Path) -> None:
    from klsac_core.checkpoint import verify_signature

    key = b"t" * 20
    gen = save_generation(tmp_path, _agent(), {"run_id": "x"}, signing_key=key)
    verify_signature(gen / "agent", key)
    assert load_latest(tmp_path) is not None


@pytest.mark.ros
def test_policy_node_with_a_key_refuses_an_unsigned_checkpoint(tmp_path: Path, workspace: Path) -> None:
    ckpt = _saved(tmp_path)
    keyfile = tmp_path / "key"
    keyfile.write_bytes(b"x" * 32)
    proc = subprocess.run([str(ROOT / "bin" / "klsac-run"), "-m", "klsac_ros.policy_node", "--ros-args",
                           "-p", f"checkpoint:={ckpt}", "-p", f"signing_key_file:={keyfile}"],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "ROS_DOMAIN_ID": "232"})
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "policy_node: cannot start:" in proc.stderr and "not signed" in proc.stderr
