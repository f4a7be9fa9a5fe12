"""Scene affinity: the views of one scene go to one worker, one after the other.

The executor keeps the scene it built while the next spec's static content
(:func:`pipeline.scene.scene_spec.static_content_key`: objects and support) is the same
("build once, render many"). That only pays when one worker gets a scene's views in a
row: handed out frame by frame from one shared queue, the views of a scene alternate
between the workers and every worker builds every scene.

Each :class:`~.records.FrameJob` carries a ``group`` — the runner sets its static content
key, so the views of one DR scene form one group and a benchmark view with its own
occluder is a group of its own — and :class:`AffinityQueue` hands the jobs out: a worker
takes the jobs of the group it is on, in the order they were put, then those of any
other group it claimed (a retry), and only then claims the oldest unclaimed group. So
groups spread over the workers and a group is never shared while its worker lives; a
worker that is lost (:meth:`AffinityQueue.release`) gives its groups back. With fewer
groups than workers, :func:`split_groups` cuts the largest into contiguous runs first, so
no worker sits idle from the start.
"""
from __future__ import annotations

from collections import deque

from .records import FrameJob


def split_groups(jobs: list[FrameJob], workers: int) -> None:
    """Cut groups of ``jobs`` (in place) until there are at least ``workers`` groups or
    every group holds one job: the largest group (the first of equal ones) is split into
    two contiguous halves of its jobs in their order (the second half's group gets a
    ``#k`` suffix). Deterministic: the same jobs and count give the same groups."""
    order: dict[str, list[FrameJob]] = {}
    for job in jobs:
        order.setdefault(job.group or job.key, []).append(job)
    groups = list(order.items())
    cuts = 0
    while groups and len(groups) < workers:
        i = max(range(len(groups)), key=lambda k: (len(groups[k][1]), -k))
        if len(groups[i][1]) < 2:
            break
        name, members = groups[i]
        half = (len(members) + 1) // 2
        cuts += 1
        tail = f"{name}#{cuts}"
        for job in members[half:]:
            job.group = tail
        groups[i:i + 1] = [(name, members[:half]), (tail, members[half:])]


class AffinityQueue:
    """Jobs not handed out yet, by group (not thread-safe: the caller locks).

    :meth:`put` a job; :meth:`take` ``(worker)`` the next job for that worker, or
    ``None`` when nothing is left that it may take (every group left is another's)."""

    def __init__(self) -> None:
        self._pending: dict[str, deque[FrameJob]] = {}  # group → jobs not handed out (claim order)
        self._owner: dict[str, int] = {}                 # group → the worker that claimed it
        self._current: dict[int, str] = {}               # worker → the group of its last job

    def __len__(self) -> int:
        return sum(len(q) for q in self._pending.values())

    def put(self, job: FrameJob) -> None:
        self._pending.setdefault(job.group or job.key, deque()).append(job)

    def take(self, worker: int) -> FrameJob | None:
        group = self._current.get(worker)
        if group not in self._pending:  # its group is done: another of its own, else a new one
            group = next((g for g in self._pending if self._owner.get(g) == worker), None)
            if group is None:
                group = next((g for g in self._pending if g not in self._owner), None)
                if group is None:
                    return None
                self._owner[group] = worker
        self._current[worker] = group
        jobs = self._pending[group]
        job = jobs.popleft()
        if not jobs:
            del self._pending[group]
        return job

    def release(self, worker: int) -> None:
        """``worker`` is gone (its scene with it): its groups may be claimed again."""
        for group in [g for g, w in self._owner.items() if w == worker]:
            del self._owner[group]
        self._current.pop(worker, None)

    def clear(self) -> None:
        """Drop every job not handed out."""
        self._pending.clear()
