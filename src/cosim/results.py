"""Results as CSV: '# key: value' lines with the run's settings, then a header and rows."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np


def write_csv(path: Path, columns: dict[str, np.ndarray], metadata: dict) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(columns)
    with path.open("w", newline="") as f:
        for key, value in metadata.items():
            f.write(f"# {key}: {json.dumps(value)}\n")
        writer = csv.writer(f)
        writer.writerow(names)
        writer.writerows(zip(*(np.asarray(columns[n]).tolist() for n in names), strict=True))
    return path


def read_csv(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    metadata, header, rows = {}, None, []
    with Path(path).open() as f:
        for line in f:
            if line.startswith("#"):
                key, _, value = line[1:].partition(":")
                metadata[key.strip()] = json.loads(value)
            elif header is None:
                header = next(csv.reader([line]))
            elif line.strip():
                rows.append([float(x) for x in line.split(",")])
    if header is None:
        raise ValueError(f"{path}: no header row")
    data = np.array(rows, float).reshape(-1, len(header))
    return {name: data[:, i] for i, name in enumerate(header)}, metadata
