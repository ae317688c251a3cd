"""Ship a distilled student as the package's reference BFM, with its evaluation.

    tasktokens eval-tracking runs/distill/student.pt --out runs/distill/eval.json
    python pretraining/ship_bfm.py runs/distill/student.pt runs/distill/eval.json --provenance pretraining/distill/provenance.json

Writes tasktokens/data/bfm/bfm.pt (the same weights and hash, the evaluation summary and the
training provenance as its metrics) and tasktokens/data/bfm/metrics.json (the full report).
"""

import argparse
import json
from pathlib import Path

from tasktokens.modules.bfm import default_bfm_path, load_bfm, save_bfm


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("student", help="a BFM checkpoint (runs/distill/student.pt)")
    parser.add_argument("report", help="its `tasktokens eval-tracking --out` JSON")
    parser.add_argument("--provenance", required=True, help="JSON: frames, wall time and commands of both stages")
    args = parser.parse_args()
    student = load_bfm(args.student, frozen=False)
    report = json.loads(Path(args.report).read_text())
    provenance = json.loads(Path(args.provenance).read_text())
    out = default_bfm_path()
    out.parent.mkdir(parents=True, exist_ok=True)
    digest = save_bfm(student, out, metrics={**report["summary"], "zero_shot_walk_forward_speed":
                                             report["zero_shot_walk_forward_speed"], "training": provenance})
    (out.parent / "metrics.json").write_text(json.dumps({"hash": digest, "training": provenance, **report}, indent=1))
    print(f"shipped {out} ({out.stat().st_size / 1e6:.1f} MB, hash {digest[:12]}) and {out.parent / 'metrics.json'}")


if __name__ == "__main__":
    main()
