"""`python -m workers --connect ENDPOINT`: one worker process (what `choreograph worker` starts)."""

from workers.simulation.threads import pin_single_thread

pin_single_thread()

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

from workers.contract.keys import DEFAULT_NAMESPACE  # noqa: E402
from workers.worker import serve  # noqa: E402

parser = argparse.ArgumentParser(prog="python -m workers")
parser.add_argument("--connect", action="append", required=True)
parser.add_argument("--namespace", default=DEFAULT_NAMESPACE)
parser.add_argument("--zenoh-config", type=Path, default=None)
parser.add_argument("--wait", type=float, default=float("inf"), help="seconds to keep retrying the first connection")
parser.add_argument("--parent-pid", type=int, default=None, help="exit when this process is no longer the parent")
args = parser.parse_args()
serve(
    args.connect, namespace=args.namespace, zenoh_config=args.zenoh_config, wait_s=args.wait, parent_pid=args.parent_pid
)
