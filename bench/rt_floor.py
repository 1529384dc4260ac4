"""Real-time quality against this machine's own floor, in one session (issue 27).

cyclictest (Debian's rt-tests) at the plant's SCHED_FIFO priority and the rig's 1 ms period,
one thread on the plant's core, memory locked, as many loops as `upshifts` has ticks; then
`amt-hil run upshifts --mode realtime` over udp_multicast in a private network namespace,
two processes, with `--rt off` and `--rt auto`, each `--repeat` times, interleaved. Prints a
Markdown table for bench/RESULTS.md: cyclictest's latency is the wake-up lateness the kernel
gives a FIFO thread on a timer, the same quantity as the plant's `lateness_ms`.

Run (root, for SCHED_FIFO and the namespace): .venv/bin/python bench/rt_floor.py [--repeat 2]
"""
from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from hil.nodes.realtime import PRIORITY

TICKS = 11_000  # upshifts
NETNS_SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
GROUP = "239.74.163.2"


def cyclictest(loops: int) -> dict:
    """p50, p99 and max wake-up latency (ms) of cyclictest -p PRIORITY["plant"] -i 1000 -a 0."""
    out = subprocess.run(["cyclictest", "-q", "-m", "-t", "1", "-a", "0", "-p", str(PRIORITY["plant"]),
                          "--policy=fifo", "-i", "1000", "-l", str(loops), "-h", "5000"],
                         capture_output=True, text=True, check=True).stdout
    hist = np.zeros(5001)
    for line in out.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)$", line.strip())
        if m:
            hist[int(m.group(1))] += int(m.group(2))
    mx = re.search(r"# Max Latencies:\s+(\d+)", out)
    cum = np.cumsum(hist) / hist.sum()
    pct = lambda q: float(np.searchsorted(cum, q)) / 1000.0  # us bins -> ms
    return {"p50": pct(0.5), "p99": pct(0.99), "max": int(mx.group(1)) / 1000.0 if mx else None}


def rig(rt: str, out: Path) -> dict:
    cmd = " ".join(["exec", sys.executable, "-m", "hil.cli", "run", "upshifts", "--bus", f"udp_multicast:{GROUP}",
                    "--mode", "realtime", "--rt", rt, "--no-trace", "--out", str(out)])
    subprocess.run(["unshare", "-n", "sh", "-c", f"{NETNS_SETUP} && {cmd}"], check=True, capture_output=True, text=True)
    h = json.loads((out / "metrics.json").read_text())["hil"]
    return {"p50": h["lateness_ms"]["p50"], "p99": h["lateness_ms"]["p99"], "max": h["lateness_ms"]["max"],
            "late": h["late_replies"] / h["ticks"] * 100, "overruns": h["overruns"], "rt": h["rt"]}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    if shutil.which("cyclictest") is None:
        print("cyclictest not found: apt-get install rt-tests", file=sys.stderr)
        return 2
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeat):
            rows.append(("cyclictest", cyclictest(TICKS)))
            for rt in ("off", "auto"):
                rows.append((f"rig --rt {rt}", rig(rt, Path(d) / f"{rt}{i}")))
    print("| run | lateness p50 (ms) | p99 (ms) | max (ms) | late replies (%) | overruns |")
    print("|---|---|---|---|---|---|")
    for name, r in rows:
        late = f"{r['late']:.3f}" if "late" in r else "-"
        print(f"| {name} | {r['p50']:.3f} | {r['p99']:.3f} | {r['max']:.3f} | {late} | {r.get('overruns', '-')} |")
    for name, r in rows:
        if "rt" in r:
            print(name, json.dumps(r["rt"]))
            break
    return 0


if __name__ == "__main__":
    sys.exit(main())
