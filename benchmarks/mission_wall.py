"""Wall time of the mission scenario over the whole deployment (21 600 s simulated), with
its recorded outputs, on this machine. Writes benchmarks/results/mission_wall.json.

    python benchmarks/mission_wall.py [--stop-time S]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from cosim.scenarios import runner

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stop-time", type=float, default=21600.0)
    args = parser.parse_args()
    start = time.perf_counter()
    columns, metadata = runner.run(ROOT / "orchestration" / "mission.ssd", args.stop_time)
    wall = time.perf_counter() - start
    out = ROOT / "benchmarks" / "results" / "mission_wall.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"simulated_s": args.stop_time, "wall_s": wall,
                               "master_s": metadata["wall_time_s"]}, indent=2))
    print(f"mission: {args.stop_time:.0f} s simulated in {wall:.1f} s "
          f"({args.stop_time / wall:.0f}x real time), {len(columns['time'])} output rows")


if __name__ == "__main__":
    main()
