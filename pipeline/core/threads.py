"""Native thread pools (BLAS, OpenMP) of a process, capped through ``threadpoolctl``.

poseforge runs several processes side by side (render workers beside Cycles' threads,
scene writers, ingest workers). Each would otherwise start one BLAS thread per core, and
those threads spin after every small product on cores another process needs: measured on
2 cores, two ingest workers were no faster than one, and a render worker spent 0.061
instead of 0.044 CPU-s per 128x96 view.
"""
from __future__ import annotations


def limit_native_threads(limit: int = 1, user_api: str | None = "blas") -> None:
    """Cap this process's native pools at ``limit`` threads (at least 1): ``user_api``
    ``"blas"`` (the BLAS pool only) or ``None`` (BLAS and OpenMP). Pools loaded later are
    not capped, so call it after ``numpy`` is imported (done here). A module-level
    function: process pools take it as ``initializer`` (``initargs=(limit, user_api)``).
    Without ``threadpoolctl`` (a Blender binary lacking poseforge's packages) it does
    nothing: the cap is a speed setting, the outputs are the same."""
    try:
        import numpy  # noqa: F401  (threadpoolctl caps the libraries loaded so far)
        from threadpoolctl import threadpool_limits
    except ImportError:
        return
    threadpool_limits(limits=max(1, int(limit)), user_api=user_api)
