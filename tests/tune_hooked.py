"""Test-only entry point: ``cranejax tune`` with an ``on_iteration`` callback.

    python tests/tune_hooked.py [--sleep S] [--nan-at K,K...] --config FILE --out DIR

runs ``tuning.cli.run`` exactly as ``cranejax tune --config FILE --out DIR
--no-progress`` does, with a ``Tuner(on_iteration=...)`` callback that sleeps
S seconds per iteration (so that a test can kill the run mid-way) and
replaces the gradient by NaN at the listed iterations (so that a test sees
the guard skip them).  Used by ``tests/test_tuning_cli.py`` only.
"""

import argparse
import sys
import time

import jax.numpy as jnp

from cranejax.cli import UsageError
from tuning import cli


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sleep", type=float, default=0.0)
    ap.add_argument("--nan-at", default="")
    ap.add_argument("--config", required=True)
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    nan_at = {int(k) for k in a.nan_at.split(",") if k.strip()}

    def on_iteration(k, grad):
        time.sleep(a.sleep)
        return grad * jnp.nan if k in nan_at else grad

    args = argparse.Namespace(config=a.config, out=a.out, resume=False, no_progress=True)
    try:
        return cli.run(args, on_iteration=on_iteration)
    except UsageError as exc:
        print(f"tune_hooked: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
