"""CleanRL's ppo_continuous_action.py (cleanrl 1.2.0, MIT) for the benchmarks that run it beside
choreograph's PPO: fetched with `pip download --no-deps` into a scratch folder (never into the repo),
unpacked from the wheel or sdist, and adapted there to gymnasium 1.x, every change printed as a diff.
"""

from __future__ import annotations

import difflib
import importlib.util
import subprocess
import sys
import tarfile
import zipfile
from collections.abc import Sequence
from pathlib import Path

CLEANRL_RELEASE, CLEANRL_FILE = "1.2.0", "cleanrl/ppo_continuous_action.py"
_NO_TENSORBOARD = """\
class SummaryWriter:  # benchmark: tensorboard is not installed; log nothing (a little less work than CleanRL does)
    def __init__(self, *args, **kwargs):
        pass

    def add_text(self, *args, **kwargs):
        pass

    def add_scalar(self, *args, **kwargs):
        pass

    def close(self):
        pass
"""
Adaptation = tuple[str, str, str, bool]  # (why, CleanRL's text, what replaces it, whether it applies here)
# Each must match exactly once.
ADAPTATIONS: list[Adaptation] = [
    (
        "gymnasium 1.x: TransformObservation takes the observation space (unchanged by a clip)",
        "env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10))",
        "env = gym.wrappers.TransformObservation(env, lambda obs: np.clip(obs, -10, 10), env.observation_space)",
        True,
    ),
    (
        "gymnasium 1.x: vector envs autoreset on the NEXT step by default (one junk step per episode); "
        "gymnasium 0.28/0.29, which CleanRL 1.2.0 was written for, reset in the SAME step",
        "for i in range(args.num_envs)]\n    )",
        "for i in range(args.num_envs)],\n        autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,\n    )",
        True,
    ),
    (
        "gymnasium 1.x: infos['final_info'] is one dict of arrays with '_episode' marking the envs that ended, "
        "not a list of per-env dicts",
        """\
            for info in infos["final_info"]:
                # Skip the envs that are not done
                if info is None:
                    continue
                print(f"global_step={global_step}, episodic_return={info['episode']['r']}")
                writer.add_scalar("charts/episodic_return", info["episode"]["r"], global_step)
                writer.add_scalar("charts/episodic_length", info["episode"]["l"], global_step)
""",
        """\
            final = infos["final_info"]
            for i in np.flatnonzero(final["_episode"]):
                print(f"global_step={global_step}, episodic_return={final['episode']['r'][i]}")
                writer.add_scalar("charts/episodic_return", final["episode"]["r"][i], global_step)
                writer.add_scalar("charts/episodic_length", final["episode"]["l"][i], global_step)
""",
        True,
    ),
    (
        "tensorboard is not installed here (torch.utils.tensorboard needs it): a no-op SummaryWriter",
        "from torch.utils.tensorboard import SummaryWriter\n",
        _NO_TENSORBOARD,
        importlib.util.find_spec("tensorboard") is None,
    ),
    (
        "distutils is gone from this Python (3.12+): strtobool inlined",
        "from distutils.util import strtobool\n",
        "def strtobool(value):  # benchmark: distutils.util.strtobool\n"
        "    return {'y': 1, 'yes': 1, 't': 1, 'true': 1, 'on': 1, '1': 1}.get(value.lower(), 0)\n",
        importlib.util.find_spec("distutils") is None,
    ),
]


def cleanrl_script(scratch: Path, label: str, extra: Sequence[Adaptation] = ()) -> tuple[Path | None, str]:
    """CleanRL's ppo_continuous_action.py, adapted in `scratch` by ADAPTATIONS and `extra` (printed as
    a diff, each line starting with `label`); (None, why) where it cannot be had."""
    download = scratch / "download"
    # cleanrl 1.2.0 declares Requires-Python <3.11; only one file is read from it, its package is never installed.
    command = [sys.executable, "-m", "pip", "download", "--no-deps", "--ignore-requires-python", "--quiet"]
    command += ["--disable-pip-version-check", f"cleanrl=={CLEANRL_RELEASE}", "-d", str(download)]
    try:
        proc = subprocess.run(command, capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired:
        return None, "`pip download` did not finish in 180 s"
    if proc.returncode != 0:
        lines = (proc.stderr or proc.stdout).strip().splitlines()
        return None, f"`pip download` failed ({proc.returncode}): {lines[-1] if lines else 'no output'}"
    original, archive = None, None
    for archive in sorted(download.iterdir()):
        if archive.suffix == ".whl":
            with zipfile.ZipFile(archive) as wheel:
                if CLEANRL_FILE in wheel.namelist():
                    original = wheel.read(CLEANRL_FILE).decode()
        elif archive.name.endswith((".tar.gz", ".tgz")):
            with tarfile.open(archive) as sdist:
                member = next((m for m in sdist.getmembers() if m.name.endswith(f"/{CLEANRL_FILE}")), None)
                if member is not None and (extracted := sdist.extractfile(member)) is not None:
                    original = extracted.read().decode()
        if original is not None:
            break
    if original is None or archive is None:
        return None, f"no {CLEANRL_FILE} in {sorted(a.name for a in download.iterdir())}"
    adapted, applied = original, []
    for why, old, new, applies in [*ADAPTATIONS, *extra]:
        if not applies:
            continue
        if adapted.count(old) != 1:
            return None, f"its text no longer matches an adaptation ({why})"
        adapted = adapted.replace(old, new)
        applied.append(why)
    script = scratch / Path(CLEANRL_FILE).name
    script.write_text(adapted)
    print(f"{label} {CLEANRL_FILE} from {archive.name}, adapted in {scratch} (not installed; never in the repo):")
    for n, why in enumerate(applied, 1):
        print(f"  {n}. {why}")
    diff = difflib.unified_diff(
        original.splitlines(keepends=True),
        adapted.splitlines(keepends=True),
        f"{archive.name}/{CLEANRL_FILE}",
        str(script),
        n=1,
    )
    print("".join(diff), end="")
    return script, archive.name
