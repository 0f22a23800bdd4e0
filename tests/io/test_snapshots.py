"""HDF5 snapshots: the .partial file, its rename on success, and readability after a crash."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import h5py
import numpy as np
import pytest

from solver.io.snapshots import (
    PARTICLES,
    SnapshotWriter,
    read_snapshot,
    snapshot_times,
    write_json_atomic,
)


def particles(n: int, shift: float = 0.0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {"gid": np.arange(n), "species": np.arange(n) % 2, "radius": np.full(n, 1e-3),
            "pos": rng.random((n, 3)) + shift, "vel": rng.random((n, 3)),
            "omega": rng.random((n, 3))}


def test_rename_on_success(tmp_path):
    with SnapshotWriter(tmp_path, {"case_name": "t"}) as w:
        assert w.partial.exists() and not w.final.exists()
        for k in range(3):
            w.write(0.1 * k, 10 * k, particles(5, shift=k))
    assert (tmp_path / PARTICLES).exists()
    assert not (tmp_path / (PARTICLES + ".partial")).exists()
    assert np.allclose(snapshot_times(tmp_path / PARTICLES), [0.0, 0.1, 0.2])
    last = read_snapshot(tmp_path / PARTICLES)
    assert last["step"] == 20 and last["pos"].shape == (5, 3)
    assert np.allclose(last["diameter"], 2e-3)
    assert np.allclose(last["pos"], particles(5, shift=2)["pos"])
    with h5py.File(tmp_path / PARTICLES) as f:
        assert f.attrs["case_name"] == "t" and bool(f.attrs["complete"])
        assert f.attrs["segsim_version"] and "pos" in f.attrs["units"]
        assert f["snapshots/000000/vel"].attrs["units"] == "m/s"


def test_exception_keeps_the_partial_name(tmp_path):
    with pytest.raises(RuntimeError), SnapshotWriter(tmp_path, {}) as w:
        w.write(0.0, 0, particles(4))
        raise RuntimeError("solver blew up")
    assert not (tmp_path / PARTICLES).exists()
    partial = tmp_path / (PARTICLES + ".partial")
    with h5py.File(partial) as f:
        assert not bool(f.attrs["complete"])
        assert list(f["snapshots"]) == ["000000"]


def test_partial_file_is_readable_after_a_hard_crash(tmp_path):
    # The process dies without closing the file (no atexit, no finally): what was flushed
    # after each snapshot must still be there.
    script = textwrap.dedent(f"""
        import os, numpy as np
        from solver.io.snapshots import SnapshotWriter
        w = SnapshotWriter({str(tmp_path)!r}, {{"case_name": "crash"}})
        for k in range(2):
            n = 3
            w.write(0.5 * k, k, {{"gid": np.arange(n), "species": np.zeros(n, int),
                                  "radius": np.ones(n), "pos": np.full((n, 3), k),
                                  "vel": np.zeros((n, 3)), "omega": np.zeros((n, 3))}})
        os._exit(3)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 3, proc.stderr
    assert not (tmp_path / PARTICLES).exists()
    partial = tmp_path / (PARTICLES + ".partial")
    assert np.allclose(snapshot_times(partial), [0.0, 0.5])
    assert np.all(read_snapshot(partial)["pos"] == 1.0)
    with h5py.File(partial) as f:   # says so itself, though its writer never closed it
        assert not bool(f.attrs["complete"])


def test_atomic_json(tmp_path):
    write_json_atomic(tmp_path / "s.json", {"a": np.float64(1.5)})
    assert (tmp_path / "s.json").read_text().strip().endswith("}")
    assert not list(tmp_path.glob("*.tmp"))


def test_field_snapshots_and_their_xdmf_name_every_dataset(tmp_path):
    """Each DataItem of snapshots.xmf names a dataset of snapshots.h5 of its dimensions."""
    import xml.etree.ElementTree as ET

    import h5py

    from solver.io.snapshots import SnapshotWriter

    nodes = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 4),
                                 np.linspace(0, 1, 3), indexing="ij"), axis=-1)
    rng = np.random.default_rng(0)
    w = SnapshotWriter(tmp_path, {"species_names": ["S", "L"]}, name="snapshots.h5",
                       grid_nodes=nodes)
    for t in (0.0, 0.01):
        parts = {"gid": np.arange(6), "species": np.array([0, 1] * 3),
                 "radius": np.full(6, 1e-3), "pos": rng.uniform(size=(6, 3)),
                 "vel": np.zeros((6, 3)), "omega": np.zeros((6, 3))}
        w.write(t, int(t * 100), parts, {"velocity": rng.normal(size=(5, 4, 3, 3)),
                                         "pressure": rng.normal(size=(5, 4, 3))})
    assert w.close(complete=True).name == "snapshots.h5"
    root = ET.parse(tmp_path / "snapshots.xmf").getroot()
    steps = root.findall("./Domain/Grid/Grid")
    assert [float(s.find("Time").get("Value")) for s in steps] == [0.0, 0.01]
    items = root.iter("DataItem")
    with h5py.File(tmp_path / "snapshots.h5") as f:
        n = 0
        for it in items:
            file, path = it.text.split(":")
            assert file == "snapshots.h5"
            dims = tuple(int(d) for d in it.get("Dimensions").split())
            assert f[path].shape == dims, path
            n += 1
    assert n == 2 * (1 + 2 + 1 + 3)     # per time: grid, 2 fields, particle centres, 3 attrs
