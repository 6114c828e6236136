"""Every ```python block of README.md runs, in order, in one namespace (later blocks use
the names of earlier ones, as a reader pasting them would), in a fresh folder.

The README uses files it does not ship (a DAQ recording, two LED videos, more recorded
runs in data/): they are made in that folder first, from the engine and a renderer
(``_make_files``). Where a block as written is too expensive for CI, or needs a machine
we do not have, SUBSTITUTIONS replaces an exact piece of its text; every entry must
still match (an edited README fails here and the table is updated with it), and
nothing else is changed.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

import matplotlib
import numpy as np
import pytest

import jbr
from synthetic import TRUE_RIG, make_runs

README = Path(__file__).resolve().parents[1] / "README.md"

#: exact README text -> what runs instead, and why
SUBSTITUTIONS: dict[str, tuple[str, str]] = {
    # a 31 x 3 x 2 sweep takes ~10 s on 2 cores: every 6th pressure of the same range
    "p_feed=jbr.psig(np.arange(15, 46)), frequency=[4, 5.3, 7]":
        ("p_feed=jbr.psig(np.arange(15, 46, 6)), frequency=[4, 5.3, 7]", "cost"),
    # the 11 x 7 default map takes ~30 s on 2 cores: a 2 x 2 grid of the same range,
    # 6 cycles per run
    "om = jbr.operating_map(frequency=np.linspace(3, 8, 11), m_load=np.linspace(2, 8, 7),":
        ("om = jbr.operating_map(frequency=np.linspace(3, 8, 2), m_load=np.linspace(2, 8, 2),"
         " n_cycles=6,", "cost"),
    # no scheduler at that address here: an in-process local cluster instead (the
    # README's comment names this alternative)
    'client = Client("tcp://scheduler:8786")':
        ("from dask.distributed import LocalCluster\n"
         "client = Client(LocalCluster(n_workers=1, threads_per_worker=1, processes=False,"
         " dashboard_address=None, silence_logs=50))", "no cluster"),
    # 96 x 51 runs and a 51 x 25 map on a real cluster: 2 x 2 grids of the same ranges
    "jbr.psig(np.arange(5, 101)), frequency=np.linspace(3, 8, 51),":
        ("jbr.psig(np.arange(5, 101, 60)), frequency=np.linspace(3, 8, 2), n_cycles=6,",
         "cost"),
    "frequency=np.linspace(3, 8, 51), m_load=np.linspace(2, 8, 25), executor=client)":
        ("frequency=np.linspace(3, 8, 2), m_load=np.linspace(2, 8, 2), executor=client, "
         "n_cycles=6)", "cost"),
    # all six candidates over two rounds take ~50 s on these runs: two candidates
    # (one a delay, one a force), one round
    "diag = jbr.diagnose(runs, base=fitted.params)":
        ('diag = jbr.diagnose(runs, base=fitted.params, max_effects=1, '
         'candidates=["valve_dead_time", "coulomb_friction"])', "cost"),
}


def python_blocks(text: str) -> list[str]:
    return re.findall(r"^```python[ \t]*\n(.*?)^```", text, flags=re.S | re.M)


def substituted(blocks: list[str]) -> list[str]:
    code = "\n#---block---\n".join(blocks)
    for old, (new, _why) in SUBSTITUTIONS.items():
        assert old in code, (f"README.md no longer contains {old!r}: update SUBSTITUTIONS "
                             "in tests/test_readme.py with the README")
        code = code.replace(old, new)
    return code.split("\n#---block---\n")


# ------------------------------------------------------------ the files it reads
OP = dict(p_feed=jbr.psig(25), frequency=5.3, m_load=3.951)  # the README's run01
PX_PER_M, BOTTOM = 1250.0, 420.0  # 1.25 px/mm; image row of the LED at z = 0
FPS = 1000.0


def _led_video(path: Path, y_px: np.ndarray) -> None:
    """An .avi of a red LED (Gaussian dot) at rows ``y_px`` on a dark, noisy frame."""
    import cv2

    h, w = 440, 64
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    wr = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"FFV1"), FPS, (w, h))
    assert wr.isOpened()
    for y in y_px:
        g = np.exp(-((xx - 32.3) ** 2 + (yy - y) ** 2) / (2 * 1.8**2))
        f = 14.0 + 220.0 * g[..., None] * np.array([0.12, 0.15, 1.0])
        f += rng.normal(0.0, 3.0, f.shape)
        wr.write(np.clip(np.round(f), 0, 255).astype(np.uint8))
    wr.release()


def _make_files(d: Path) -> None:
    rig = TRUE_RIG.replace(**OP)
    n_cycles = 2
    t_end = n_cycles / OP["frequency"]
    tr = jbr.simulate(rig, t_end=t_end + 0.01, dt=1e-4, sample_dt=1e-4)
    t = np.arange(0.0, t_end, 1 / FPS)
    z = np.interp(t, tr.t, tr.z)
    _led_video(d / "run01.avi", BOTTOM - PX_PER_M * z)
    # the full-stroke trial: at rest at the bottom, then at the top stop
    stroke = np.r_[np.zeros(20), np.full(20, jbr.Params().stroke)]
    _led_video(d / "fullstroke.avi", BOTTOM - PX_PER_M * stroke)
    # the DAQ file: transducer voltages of both pressures, 2 kHz (the README's
    # calibration points are 0.45 V per 10 psi from 1.16 V at 0 psig)
    td = np.arange(0.0, t_end, 5e-4)
    volts = {c: 1.16 + 0.045 * (np.interp(td, tr.t, getattr(tr, c)) - rig.p_atm) / jbr.psig(1)
             for c in ("p_lower", "p_upper")}
    import pandas as pd

    pd.DataFrame({"t": td, "v_lower": volts["p_lower"], "v_upper": volts["p_upper"]}).to_csv(
        d / "daq01.csv", index=False)
    # data/ holds other recorded runs too (diagnose needs 3 operating points or more)
    (d / "data").mkdir()
    for m in make_runs(TRUE_RIG, n_cycles=2)[1:4]:
        m.to_csv(d / "data" / f"{m.name}.csv")


def test_readme_python_blocks_run(tmp_path, monkeypatch):
    blocks = python_blocks(README.read_text())
    assert len(blocks) >= 3, "README.md has fewer ```python blocks than expected"
    matplotlib.use("Agg")
    _make_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__readme__"}
    try:
        for i, code in enumerate(substituted(blocks)):
            t0 = time.perf_counter()
            try:
                exec(compile(code, f"README.md python block {i + 1}", "exec"), ns)
            except Exception as exc:
                pytest.fail(f"README.md python block {i + 1} failed: {exc!r}\n{code}")
            print(f"README.md python block {i + 1}: {time.perf_counter() - t0:.1f} s")
    finally:
        client = ns.get("client")
        if client is not None:
            cluster = client.cluster
            client.close()
            if cluster is not None:
                cluster.close()
    # what the blocks say they write is there and holds what they computed
    import xarray as xr

    with xr.open_dataset(tmp_path / "sweep.nc") as f:
        assert "a_mix" in f and f.sizes["p_feed"] > 1
    assert (tmp_path / "table_5_2.csv").stat().st_size > 100
    assert (tmp_path / "data" / "run01.csv").exists() and (tmp_path / "out").is_dir()
    assert len(ns["runs"]) == 4 and ns["run"].params.frequency == 5.3
