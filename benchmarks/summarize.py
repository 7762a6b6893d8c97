"""Print every benchmark row file as one compact table per benchmark name."""

import glob
import json
import os

SKIP = {"device_kind", "num_devices", "jax", "python", "mujoco", "flax", "optax", "git_sha",
        "time", "name"}


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    for path in sorted(glob.glob(os.path.join(here, "rows*.jsonl"))):
        rows = [json.loads(line) for line in open(path) if line.strip()]
        print(f"## {os.path.basename(path)} ({rows[0]['device_kind'] if rows else '-'})")
        for r in rows:
            fields = ", ".join(f"{k}={v}" for k, v in r.items() if k not in SKIP)
            print(f"- {r['name']}: {fields}")
        print()


if __name__ == "__main__":
    main()
