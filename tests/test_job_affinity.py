"""Scene affinity of the job runner (no Blender: the ray-casting stand-in worker): the views
of one scene go to one worker, in view order, scenes spread over the workers — on the
local backend and on the Ray backend's driver (Ray faked) — and resume and failures work
as before."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
from benchmark_fixtures import stand_in_renderer
from spec_fixtures import make_spec
from test_jobs import _fake_ray_module

from pipeline.jobs import render_frames
from pipeline.jobs.affinity import AffinityQueue, split_groups
from pipeline.jobs.records import FrameJob
from pipeline.scene.frame_key import raw_frame_dir

N_SCENES, N_VIEWS = 3, 5


def _scene_specs(n_scenes=N_SCENES, n_views=N_VIEWS) -> list[dict]:
    """``n_scenes`` scenes (each its own objects: the box moves by 1 cm per scene) of
    ``n_views`` views (the camera moves), scene by scene."""
    specs = []
    for s in range(1, n_scenes + 1):
        for i in range(n_views):
            spec = make_spec(im_id=i, scene_id=s, width=48, height=36, fx=60.0, fy=55.0, samples=1)
            spec["objects"][0]["T_world_object"][0][3] += 0.01 * s
            specs.append(spec)
    return specs


def _requests(raw_root: Path, skip: dict | None = None) -> dict[int, list[str]]:
    """Per worker index, the frame keys its worker process was asked for, in order (the
    stand-in worker logs each request in ``.logs/worker-<i>.log``); ``skip``: bytes of
    each log to leave out (an earlier run's)."""
    out = {}
    for log in sorted((raw_root / ".logs").glob("worker-*.log")):
        i = int(log.stem.split("-")[1])
        text = log.read_bytes()[(skip or {}).get(i, 0):].decode()
        out[i] = [line.split()[1] for line in text.splitlines() if line.startswith("request ")]
    return out


def _log_sizes(raw_root: Path) -> dict[int, int]:
    return {int(p.stem.split("-")[1]): p.stat().st_size for p in (raw_root / ".logs").glob("worker-*.log")}


def _scene(key: str) -> str:
    return key.rsplit("/", 1)[0]


def _assert_affinity(requests: dict[int, list[str]], expected_keys: list[str]) -> None:
    """Every expected frame was asked for once; each scene's frames by one worker, in view
    order; every worker rendered a scene."""
    asked = [k for keys in requests.values() for k in keys]
    assert sorted(asked) == sorted(expected_keys)
    owner: dict[str, int] = {}
    for w, keys in requests.items():
        for k in keys:
            assert owner.setdefault(_scene(k), w) == w, f"{_scene(k)} rendered by workers {owner[_scene(k)]} and {w}"
        for scene in {_scene(k) for k in keys}:
            views = [k for k in keys if _scene(k) == scene]
            assert views == sorted(views), f"worker {w} got the views of {scene} out of order: {views}"
            # ... and one after the other, not interleaved with another scene's
            first = keys.index(views[0])
            assert keys[first:first + len(views)] == views, f"worker {w} interleaved {scene}: {keys}"
    assert len(requests) == 2 and all(requests.values())


@pytest.fixture(scope="module")
def renderer(tmp_path_factory):
    return stand_in_renderer(tmp_path_factory.mktemp("bin"))


def _render(specs, root, renderer, **kw):
    return render_frames(specs, root, workers=2, blender=renderer, progress=False, **kw)


@pytest.mark.parametrize("backend", ["local", "ray"])
def test_each_scene_goes_to_one_worker_in_view_order_and_resume_skips_done_frames(renderer, tmp_path, monkeypatch,
                                                                                  backend):
    if backend == "ray":
        monkeypatch.setitem(sys.modules, "ray", _fake_ray_module())
    specs = _scene_specs()
    keys = [f"test/{s['frame']['scene_id']:06d}/{s['frame']['im_id']:06d}" for s in specs]
    root = tmp_path / "raw"
    # A first run that stopped early: the first two views of every scene and all of scene 3.
    first = [s for s in specs if s["frame"]["im_id"] < 2 or s["frame"]["scene_id"] == 3]
    summary = _render(first, root, renderer, backend=backend)
    assert summary.ok and summary.rendered == len(first) == 9
    _assert_affinity(_requests(root), [k for k, s in zip(keys, specs) if s in first])
    stat = lambda s: (lambda st: (st.st_ino, st.st_mtime_ns))((raw_frame_dir(root, s) / "meta.json").stat())
    done = {k: stat(s) for k, s in zip(keys, specs) if s in first}

    before = _log_sizes(root)
    summary = _render(specs, root, renderer, backend=backend)
    assert summary.ok and summary.skipped == 9 and summary.rendered == 6 and summary.total == 15
    rest = [k for k, s in zip(keys, specs) if s not in first]
    again = _requests(root, skip=before)
    # Only the unfinished views were asked for: scenes 1 and 2, views 2..4, one worker each.
    assert sorted(k for ks in again.values() for k in ks) == sorted(rest)
    _assert_affinity(again, rest)
    for k, s in zip(keys, specs):  # finished frames were left alone, the others are complete
        assert (raw_frame_dir(root, s) / "gt.exr").is_file()
        if k in done:
            assert stat(s) == done[k]


def test_all_fifteen_views_one_run(renderer, tmp_path):
    specs = _scene_specs()
    summary = _render(specs, tmp_path, renderer)
    assert summary.ok and summary.rendered == 15
    requests = _requests(tmp_path)
    _assert_affinity(requests, [f.key for f in summary.frames])
    # The summary's record of who rendered what agrees with the workers' own logs.
    assert {w: [f.key for f in summary.frames if f.worker == w] for w in (0, 1)} == requests


def test_a_failing_view_is_retried_by_its_scene_worker_and_the_scene_goes_on(renderer, tmp_path):
    specs = _scene_specs()
    bad = "test/000002/000001"
    summary = _render(specs, tmp_path, renderer, env={"POSEFORGE_FAKE_FAIL_KEY": bad})
    assert summary.rendered == 14 and summary.retried == 1
    assert [f.to_dict() for f in summary.failures] == [{"key": bad, "attempts": 2, "error": "fake failure"}]
    requests = _requests(tmp_path)
    (w,) = [w for w, ks in requests.items() if bad in ks]
    assert requests[w].count(bad) == 2                    # both attempts on the scene's worker
    scene2 = [k for k in requests[w] if _scene(k) == "test/000002"]
    assert sorted(set(scene2)) == [f"test/000002/{i:06d}" for i in range(N_VIEWS)]
    assert all(_scene(k) != "test/000002" for ws, ks in requests.items() if ws != w for k in ks)


def test_fewer_scenes_than_workers_split_into_contiguous_runs(renderer, tmp_path):
    """One scene of 5 views on 2 workers: both work, each on a contiguous run of views."""
    summary = _render(_scene_specs(1, 5), tmp_path, renderer)
    assert summary.ok and summary.rendered == 5
    requests = _requests(tmp_path)
    assert sorted(requests) == [0, 1]
    runs = sorted(requests.values())
    assert runs == [[f"test/000001/{i:06d}" for i in range(3)], [f"test/000001/{i:06d}" for i in range(3, 5)]]


# --- the queue and the split on their own ----------------------------------------------------
def _jobs(groups: str) -> list[FrameJob]:
    """One job per letter, its group the letter: ``"aab"`` → a0, a1, b2."""
    return [FrameJob({}, f"{g}{i}", "", "", group=g) for i, g in enumerate(groups)]


def test_queue_keeps_a_worker_on_its_group_then_claims_the_oldest_unclaimed():
    q = AffinityQueue()
    for job in _jobs("aaabbc"):
        q.put(job)
    assert q.take(0).key == "a0" and q.take(1).key == "b3"
    assert q.take(1).key == "b4" and q.take(0).key == "a1"
    assert q.take(1).key == "c5"              # b is done: the oldest unclaimed group
    assert q.take(1) is None                  # a is worker 0's
    q.put(FrameJob({}, "b9", "", "", group="b", attempt=1))   # a retry of b: still worker 1's
    assert q.take(0).key == "a2" and q.take(0) is None
    assert q.take(1).key == "b9" and len(q) == 0


def test_queue_release_gives_a_lost_workers_groups_to_the_others():
    q = AffinityQueue()
    for job in _jobs("aabb"):
        q.put(job)
    assert q.take(0).key == "a0" and q.take(1).key == "b2"
    assert q.take(1).key == "b3" and q.take(1) is None
    q.release(0)
    assert q.take(1).key == "a1"


def test_split_groups_cuts_the_largest_into_contiguous_halves():
    jobs = _jobs("aaaaab")
    split_groups(jobs, 3)
    assert [j.group for j in jobs] == ["a", "a", "a", "a#1", "a#1", "b"]
    jobs = _jobs("aab")
    split_groups(jobs, 2)                     # enough groups: unchanged
    assert [j.group for j in jobs] == ["a", "a", "b"]
    jobs = _jobs("ab")
    split_groups(jobs, 4)                     # single jobs cannot be cut
    assert [j.group for j in jobs] == ["a", "b"]


def _ray_with_a_late_node():
    """The faked Ray, but worker 1's actor is not placed (its calls never finish) until
    waiting is all the driver can do — a node that joins only after the others ran dry."""
    ray = _fake_ray_module()
    placed = {"late": False}

    def up(ref) -> bool:
        return placed["late"] or not ref.fn.__self__.worker.log_path.name.startswith("worker-1")

    def wait(refs, num_returns=1, timeout=None):
        ok = [r for r in refs if up(r)]
        if len(ok) < num_returns and timeout is None:  # a blocking wait: time passes, the node comes up
            placed["late"] = True
            ok = list(refs)
        return ok[:num_returns], [r for r in refs if r not in ok[:num_returns]]

    ray.wait = wait
    ray.kill = lambda actor: None
    return ray


def test_a_ray_actor_not_placed_yet_claims_no_scene(renderer, tmp_path, monkeypatch):
    """Worker 1 has no place on the cluster: it takes no scene meanwhile, so worker 0
    renders every scene, in order, instead of scene 2 waiting for a node."""
    monkeypatch.setitem(sys.modules, "ray", _ray_with_a_late_node())
    specs = _scene_specs()
    summary = _render(specs, tmp_path, renderer, backend="ray")
    assert summary.ok and summary.rendered == 15
    requests = _requests(tmp_path)
    assert requests.get(1, []) == []
    assert requests[0] == sorted(requests[0]) and len(requests[0]) == 15


def test_a_lost_ray_actor_gives_its_scene_back_and_the_job_completes(renderer, tmp_path, monkeypatch):
    """Worker 0's actor is lost while rendering view 2 of scene 1: the frame is retried,
    the actor replaced, and every frame ends up rendered once."""
    ray = _fake_ray_module()
    real_get, lost = ray.get, []

    def get(ref):
        if not isinstance(ref, list) and ref.fn.__name__ == "render" and ref.args[0].key == "test/000001/000002" \
                and not lost:
            lost.append(ref.args[0].key)
            raise RuntimeError("the actor's node died")
        return real_get(ref)

    ray.get = get
    monkeypatch.setitem(sys.modules, "ray", ray)
    summary = _render(_scene_specs(), tmp_path, renderer, backend="ray")
    assert lost and summary.ok and summary.rendered == 15
    assert summary.worker_restarts == 1 and summary.retried == 1
    requests = _requests(tmp_path)
    assert sorted(k for ks in requests.values() for k in ks) == sorted(f.key for f in summary.frames)
