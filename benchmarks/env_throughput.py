"""Env throughput benchmark; same as `tasktokens bench --results benchmarks/RESULTS.md`."""

import os
import sys
from pathlib import Path

from tasktokens.cli import main

if __name__ == "__main__":
    results = os.path.relpath(Path(__file__).with_name("RESULTS.md"))
    main(["bench", "--results", results, *sys.argv[1:]])
