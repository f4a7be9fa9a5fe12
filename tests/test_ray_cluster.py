"""The Ray backend on a real cluster on loopback: a head and a worker node started as
separate processes (``ray start``), the worker node killed in the middle of a render
and restarted; the dataset equals the one the local backend writes.

Only this test's own processes are stopped (their process groups are killed): a global
``ray stop`` would also stop other Ray instances on the machine.
"""
from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from benchmark_fixtures import make_catalog
from benchmark_fixtures import run_render_cli as run_cli

from pipeline.commands import render

ray = pytest.importorskip("ray")

RAY = str(Path(sys.executable).parent / "ray")
# Enough samples that a frame takes about a second: the kill must land while the worker
# node still has frames in flight (1-spp frames finish before a killed node is noticed).
ARGS = ["--views", "2", "--candidates", "40", "--visibility", "1,0.5", "--resolution", "128x96", "--samples", "48",
        "--denoiser", "none", "--quiet"]
N_IMAGES = 8
#: Fast failure detection, so a killed node is noticed in about a second.
RAY_ENV = {"RAY_USAGE_STATS_ENABLED": "0", "RAY_health_check_period_ms": "500",
           "RAY_health_check_failure_threshold": "3", "RAY_health_check_timeout_ms": "500"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Node:
    """``ray start ... --block`` in its own process group (so killing the group kills the
    node's raylet, its Ray workers and their Blender processes, and nothing else)."""

    def __init__(self, args: list, log: Path):
        env = {**os.environ, **RAY_ENV}
        self.log = open(log, "ab")
        self.proc = subprocess.Popen([RAY, "start", "--block", "--disable-usage-stats", *args], env=env,
                                     stdout=self.log, stderr=subprocess.STDOUT, start_new_session=True)

    def kill(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
        else:  # the leader exited; its group may live on
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(timeout=30)
        self.log.close()


def _alive_nodes() -> int:
    return sum(1 for n in ray.nodes() if n["Alive"])


def _wait_nodes(n: int, timeout_s: float = 40.0) -> None:
    deadline = time.time() + timeout_s
    while time.time() < deadline and _alive_nodes() < n:
        time.sleep(0.2)
    assert _alive_nodes() >= n, f"the cluster did not reach {n} nodes in {timeout_s:.0f} s"


def _connect(address: str, head: _Node, timeout_s: float = 40.0) -> None:
    """Wait (bounded) for the head's GCS port, then join the cluster as its driver (the
    render job reuses this connection)."""
    host, port = address.rsplit(":", 1)
    deadline = time.time() + timeout_s
    while True:
        assert head.proc.poll() is None, f"ray start --head exited (log: {head.log.name})"
        try:
            socket.create_connection((host, int(port)), timeout=1).close()
            break
        except OSError:
            assert time.time() < deadline, f"the head did not listen in {timeout_s:.0f} s (log: {head.log.name})"
            time.sleep(0.2)
    ray.init(address=address, log_to_driver=False)


def _gt_files(out: Path) -> dict:
    files = {}
    for p in sorted(out.glob("test/*/*")):
        if p.is_file() and p.suffix == ".json":
            files[str(p.relative_to(out))] = p.read_bytes()
        elif p.is_dir():
            for f in sorted(p.iterdir()):
                files[str(f.relative_to(out))] = f.read_bytes()
    return files


@pytest.mark.blender
def test_loopback_cluster_with_a_killed_worker_node_equals_local(tmp_path, monkeypatch):
    catalog = make_catalog(tmp_path / "catalog", names=("lpart", "crate")).root
    local = tmp_path / "local"
    assert run_cli(["render", "benchmark", "--catalog", str(catalog), "--out", str(local), *ARGS]) == 0

    port = _free_port()
    address = f"127.0.0.1:{port}"
    nodes, session = [], None
    out = tmp_path / "cluster"
    try:
        # A short session folder: Ray's Unix socket paths must fit in 107 bytes.
        session = tempfile.mkdtemp(prefix="pfray", dir="/tmp")
        head = _Node(["--head", "--port", str(port), "--node-ip-address", "127.0.0.1", "--num-cpus", "1",
                      "--include-dashboard=false", "--temp-dir", session], tmp_path / "head.log")
        nodes.append(head)
        for k, v in RAY_ENV.items():  # the driver's side of the failure detection
            monkeypatch.setenv(k, v)
        _connect(address, head)
        worker = _Node(["--address", address, "--node-ip-address", "127.0.0.1", "--num-cpus", "1"], tmp_path / "w1.log")
        nodes.append(worker)
        _wait_nodes(2)
        result = {}
        argv = ["render", "benchmark", "--catalog", str(catalog), "--out", str(out), *ARGS,
                "--backend", "ray", "--ray-address", address, "--workers", "2", "--ray-num-cpus", "1"]
        job = threading.Thread(target=lambda: result.setdefault("code", run_cli(argv)), daemon=True)
        job.start()
        raw = out / ".poseforge" / "raw"
        deadline = time.time() + 90
        while time.time() < deadline and len(list(raw.glob("test/*/*/meta.json"))) < 2:
            time.sleep(0.05)
        n_before = len(list(raw.glob("test/*/*/meta.json")))
        assert 2 <= n_before < N_IMAGES, "the kill must land in the middle of the render"
        worker.kill()           # the worker node dies with its actors and Blender workers
        time.sleep(1.0)
        nodes.append(_Node(["--address", address, "--node-ip-address", "127.0.0.1", "--num-cpus", "1"],
                           tmp_path / "w2.log"))
        job.join(timeout=150)
        assert not job.is_alive(), "the cluster job did not finish"
    finally:
        if ray.is_initialized():
            ray.shutdown()
        for node in reversed(nodes):
            node.kill()
        if session:
            shutil.rmtree(session, ignore_errors=True)
    assert result["code"] == 0
    import json

    summary = json.loads((out / render.SUMMARY_FILE).read_text())
    assert summary["backend"] == "ray" and summary["images_written"] == N_IMAGES
    assert summary["render_job"]["failures"] == []
    # Frames lost with the node were rendered again by the restarted node's workers.
    assert summary["render_job"]["worker_restarts"] >= 1 and summary["render_job"]["retried"] >= 1
    ref, got = _gt_files(local), _gt_files(out)
    assert len(ref) > 3 * N_IMAGES and ref.keys() == got.keys() and [k for k in ref if ref[k] != got[k]] == []
