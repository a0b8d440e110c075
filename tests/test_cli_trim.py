"""``xcell-trim`` as a process: its JSON interface and its error handling."""

import json
import subprocess
import sys

import numpy as np

from tests.appendix_a import PRINTED

KEYS = ["u", "v", "w", "phi", "theta", "psi", "p", "q", "r", "a1", "b1", "omega",
        "delta_lon", "delta_lat", "delta_col", "delta_r", "delta_t"]


def _run(*args):
    return subprocess.run([sys.executable, "-m", "sitl.cli.trim", *args], capture_output=True,
                          text=True, timeout=120)


def test_thesis_hover_json_reproduces_appendix_a():
    p = _run("--profile", "thesis", "--speed", "0", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert set(KEYS) <= set(doc["trim"])
    a, b = np.array(doc["A"]), np.array(doc["B"])
    assert a.shape == (11, 11) and b.shape == (11, 5)
    a_p, b_p = PRINTED[0.0]
    assert np.max(np.abs(a - a_p)) <= 0.003
    assert np.max(np.abs(b[:, [0, 1, 2, 4]] - b_p[:, [0, 1, 2, 4]])) <= 0.04
    assert len(doc["modes"]) == 11 and {"re", "im", "zeta", "wn"} <= set(doc["modes"][0])
    assert doc["trim"]["omega"] == 167.0


def test_physical_forward_flight_text_report_names_the_modes():
    p = _run("--profile", "physical", "--speed", "15")
    assert p.returncode == 0, p.stderr
    assert "Natural modes" in p.stdout and "physical profile" in p.stdout


def test_unreachable_trim_exits_with_a_clear_message():
    p = _run("--profile", "physical", "--speed", "0", "--climb", "50")
    assert p.returncode == 3
    assert "xcell-trim:" in p.stderr and "Traceback" not in p.stderr
    p = _run("--profile", "nonsense")
    assert p.returncode == 2
