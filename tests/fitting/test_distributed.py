"""fit-batch across processes (issue 10.6): shares, gathering, two local processes."""

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

import jaxfur
from jaxfur.cli import main
from jaxfur.fitting._distributed import gather, share


def test_every_fit_in_exactly_one_share():
    for n in (1, 2, 5, 8):
        for procs in (1, 2, 3):
            parts = [share(n, p, procs) for p in range(procs)]
            flat = sorted(i for part in parts for i in part)
            assert flat == list(range(n))
            assert max(map(len, parts)) - min(map(len, parts)) <= 1
    with pytest.raises(ValueError, match="process id 2"):
        share(4, 2, 2)


def test_one_process_gathers_itself():
    assert gather({"a": [1, 2]}) == [{"a": [1, 2]}]


def test_the_process_flags_go_together(tmp_path, capsys):
    m = tmp_path / "m.toml"
    m.write_text('[[fit]]\nname = "a"\ntargets = ["x.png:fu=0"]\n')
    code = main(["fit-batch", str(m), "--out", str(tmp_path / "o"), "--num-processes", "2"])
    assert code == 2
    assert "go together" in capsys.readouterr().err


def _free_port():
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.extensive
def test_two_local_processes_write_one_batch(tmp_path, tiger_fit_problem):
    """Two processes on this machine, joined by jax.distributed (Gloo on CPU): each fits
    one of the two animals, process 0 writes batch.json with both."""
    sc, gb, truth, targets = tiger_fit_problem
    (tmp_path / "s.toml").write_text("[camera]\nwidth = 48\nheight = 36\n")
    lines = []
    for name, preset in (("tiger", "tiger"), ("dog", "dog")):
        wd = jaxfur.preset(preset)
        for i, fu in enumerate((0.0, 1.0)):
            np.save(tmp_path / f"{name}{i}.npy", np.asarray(jaxfur.shade(gb, wd, sc.lights, fu=fu)))
        wd.save(tmp_path / f"{name}.json")
        lines.append(
            f'[[fit]]\nname = "{name}"\nscene = "s.toml"\ntruth = "{name}.json"\n'
            f'targets = ["{name}0.npy:fu=0", "{name}1.npy:fu=1"]\n'
        )
    (tmp_path / "m.toml").write_text("\n".join(lines))
    port = _free_port()
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_ENABLE_X64", "XLA_FLAGS")}
    cmd = [sys.executable, "-m", "jaxfur.cli", "fit-batch", str(tmp_path / "m.toml"), "--out",
           str(tmp_path / "out"), "--params", "Ks", "--no-compile-cache", "--coordinator",
           f"localhost:{port}", "--num-processes", "2", "--process-id"]  # fmt: skip
    procs = [
        subprocess.Popen(
            cmd + [str(i)],
            env=env,
            cwd=root,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        for i in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    for p, (_o, e) in zip(procs, outs):
        assert p.returncode == 0, e[-3000:]
    batch = json.loads((tmp_path / "out" / "batch.json").read_text())
    assert batch["processes"] == 2 and set(batch["fits"]) == {"tiger", "dog"}
    for name in ("tiger", "dog"):
        assert batch["fits"][name]["converged"]
        rep = json.loads((tmp_path / "out" / name / "report.json").read_text())
        assert rep["parameter_error"]["wet.Ks"]["rel_error"] < 1e-3
