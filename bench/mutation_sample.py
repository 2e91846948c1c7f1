"""Mutation testing (cosmic-ray, outside CI) on a sample of mutants of the four core areas.

For each area (wire protocol, stream assembly, processing, RF world) this writes a
cosmic-ray config whose test command runs that area's own test files, lets cosmic-ray
list every mutant, keeps at most one mutant per source location (a random operator
there) and then a random sample of ``--per-area`` locations (fixed ``--seed``), so the
run fits a time budget while spreading over the code. Run it in a scratch copy of the
tree (it mutates files in place, and cosmic-ray restores them after each mutant):

    git archive HEAD | tar -x -C /tmp/mut && cd /tmp/mut
    python bench/mutation_sample.py --per-area 120 init
    cosmic-ray exec mutation/<area>.toml mutation/<area>.sqlite     # one per area
    python bench/mutation_sample.py report

``report`` prints each surviving mutant (file, line, operator, diff) and, on its last
line, one JSON object with per-area counts. Needs cosmic-ray 8.x: ``pip install -e ".[mutation]"``.
"""
from __future__ import annotations

import argparse
import json
import random
import sqlite3
import subprocess
import sys
from pathlib import Path

AREAS = {
    "protocol": (["firmware_protocol/frame.py", "firmware_protocol/stream.py"],
                 "tests/test_protocol_frames.py tests/test_vectors.py"),
    "assembly": (["drivers/stream_assembly.py"], "tests/test_stream_assembly.py"),
    "processing": (["hil/processing/detect.py", "hil/processing/range.py"], "tests/test_processing.py"),
    "rf": (["mocks/rf/synth.py", "mocks/rf/vco.py", "mocks/rf/trajectory.py", "mocks/rf/adc.py"],
           "tests/test_rf_world.py"),
    # second round
    "schema": (["firmware_protocol/codec.py", "firmware_protocol/schema.py"],
               "tests/test_protocol_frames.py tests/test_vectors.py"),
    "targets": (["hil/processing/targets.py"], "tests/test_processing.py"),
}
OUT = Path("mutation")


def _config(area: str) -> str:
    modules, tests = AREAS[area]
    return (f"[cosmic-ray]\nmodule-path = {json.dumps(modules)}\ntimeout = 60.0\nexcluded-modules = []\n"
            f"test-command = \"{sys.executable} -m pytest -x -q -p no:cacheprovider {tests}\"\n\n"
            "[cosmic-ray.distributor]\nname = \"local\"\n")


def init(per_area: int, seed: int, areas: list[str]) -> None:
    OUT.mkdir(exist_ok=True)
    rng = random.Random(seed)
    for area in areas:
        cfg, db = OUT / f"{area}.toml", OUT / f"{area}.sqlite"
        cfg.write_text(_config(area))
        db.unlink(missing_ok=True)
        subprocess.run(["cosmic-ray", "init", str(cfg), str(db)], check=True)
        con = sqlite3.connect(db)
        rows = con.execute("select job_id, module_path, start_pos_row, start_pos_col from mutation_specs").fetchall()
        by_place: dict[tuple, list[str]] = {}
        for job, module, row, col in rows:
            by_place.setdefault((module, row, col), []).append(job)
        places = sorted(by_place)
        chosen = {rng.choice(sorted(by_place[p])) for p in rng.sample(places, min(per_area, len(places)))}
        drop = [(job,) for job, *_ in rows if job not in chosen]
        con.executemany("delete from mutation_specs where job_id = ?", drop)
        con.executemany("delete from work_items where job_id = ?", drop)
        con.commit()
        print(f"{area}: {len(rows)} mutants at {len(places)} locations; kept {len(chosen)}")


def report() -> None:
    summary = {}
    for area in AREAS:
        db = OUT / f"{area}.sqlite"
        if not db.exists():
            continue
        con = sqlite3.connect(db)
        rows = con.execute(
            "select s.module_path, s.start_pos_row, s.operator_name, r.test_outcome, r.worker_outcome, r.diff "
            "from mutation_specs s left join work_results r on s.job_id = r.job_id "
            "order by s.module_path, s.start_pos_row").fetchall()
        counts: dict[str, int] = {}
        for module, row, op, outcome, worker, diff in rows:
            key = "pending" if worker is None else (outcome if worker.upper() == "NORMAL" else worker)
            counts[key.lower()] = counts.get(key.lower(), 0) + 1
            if (outcome or "").upper() == "SURVIVED":
                print(f"--- {area} {module}:{row} {op}\n{diff}")
        summary[area] = counts
    print(json.dumps(summary))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", choices=("init", "report"))
    parser.add_argument("--per-area", type=int, default=120)
    parser.add_argument("--seed", type=int, default=9)
    parser.add_argument("--areas", default="protocol,assembly,processing,rf",
                        help=f"comma-separated, of: {', '.join(AREAS)}")
    args = parser.parse_args()
    init(args.per_area, args.seed, args.areas.split(",")) if args.command == "init" else report()


if __name__ == "__main__":
    main()
