"""`python -m bench.reliability [--quick] [--only SECTION ...]`: run, write PREFIX.json/.md."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from bench.common import ROOT
from bench.reliability.harness import run
from bench.reliability.report import markdown
from trainer.report import code_version, machine

SECTIONS = ("fuzz", "security", "artifacts", "crash", "consistency", "load", "bodies")


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.reliability", description=__doc__)
    p.add_argument("--out", default=str(ROOT / "reports" / "reliability"), help="PREFIX")
    p.add_argument("--work", default=str(ROOT / "runs" / "reliability"), help="scratch directory")
    p.add_argument("--quick", action="store_true", help="a smoke run: few examples, one kill")
    p.add_argument("--only", nargs="+", choices=SECTIONS)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    work = Path(args.work) / time.strftime("%Y%m%d-%H%M%S")
    started = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    t0 = time.perf_counter()
    head = {
        "command": " ".join(
            [
                "python -m bench.reliability",
                shlex.join(sys.argv[1:] if argv is None else list(argv)),
            ]
        ).strip(),
        "machine": machine(),
        "started": started,
        **code_version(),  # which code made the figures
        "quick": args.quick,
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    work.mkdir(parents=True, exist_ok=True)
    partial = work / "partial.json"

    def checkpoint(sections: dict) -> None:  # what is done so far survives a later failure
        partial.write_text(json.dumps({**head, **sections}, indent=2, default=str))

    result = {
        **head,
        **run(work, quick=args.quick, seed=args.seed, only=args.only, checkpoint=checkpoint),
    }
    result["seconds"] = round(time.perf_counter() - t0, 1)
    out.with_suffix(".json").write_text(json.dumps(result, indent=2, default=str))
    out.with_suffix(".md").write_text(markdown(result))
    print(markdown(result))
    failed = any(isinstance(v, dict) and "error" in v for v in result.values())
    return 1 if failed else 0
