"""What the benchmark scripts share: print the Markdown, write the JSON and the Markdown where asked."""

from __future__ import annotations

import json
from pathlib import Path


def map_jobs(fn, jobs: list, processes: int) -> list:
    """``[fn(j) for j in jobs]``, in ``processes`` spawned processes when more than one."""
    if processes <= 1:
        return [fn(j) for j in jobs]
    import multiprocessing as mp
    with mp.get_context("spawn").Pool(processes) as pool:
        return pool.map(fn, jobs, chunksize=4)


def emit(rep: dict, md: str, json_path: Path | None, md_path: Path | None) -> None:
    print(md)
    if json_path:
        json_path.write_text(json.dumps(rep, indent=1) + "\n")
    if md_path:
        md_path.write_text(md)
