"""Where a compiled env program spends its device time: per XLA op (fusion, custom call), with the
JAX source lines it came from.

    python experiments/bench/kernel_profile.py --program observe --envs 4096 --objects train
    python experiments/bench/kernel_profile.py --program step --envs 4096 --set env.physics.impl=warp
    python experiments/bench/kernel_profile.py --program observe --envs 4 --objects box_7x7x3 --points 256  # CPU

Builds the env as bench_env.py does (the CLI's env config, `--set env.*` on top, the built-in
`--objects` taken in turn, random training starts), compiles one program (`step`: the whole
decision step; `act`: the physics; `observe`: the IBS), runs it twice, then `--repeats` times
under `jax.profiler.trace` (with a Perfetto trace, a JSON file). The trace's events that carry
the name of an instruction of the compiled module are summed per instruction: on a GPU, the
profiler's "XLA Ops" line (a Warp FFI call is one custom call there); on a CPU, the thunks. Each
row names the instruction's JAX op (its `op_name` metadata) and the innermost project source
lines of its stack (the module's StackFrames table). GPU kernels of no instruction (Warp's own)
are listed apart. The program's wall time per call, timed without the profiler, is in the header.
The same time is summed per step part (PARTS: the IBS, Q1, the physics, the rest), from the
files and functions on each op's stack. Writes a markdown table to --out and prints it.
"""

from __future__ import annotations

import argparse
import datetime
import gzip
import json
import re
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # experiments/: common.py

import jax
import jax.numpy as jnp
from common import timed

from xhand_mjx import hands, overrides
from xhand_mjx.env import poses
from xhand_mjx.env.core import ACTION_DIM, GraspEnv
from xhand_mjx.env.state import train_env_config
from xhand_mjx.objects.prepare import prepare_builtin

REPO = Path(__file__).resolve().parents[2]
PROJECT_FILES = ("xhand_mjx/", "mjx/")  # the stack frames worth naming


def source_table(hlo: str) -> dict[int, list[str]]:
    """stack_frame_id -> its frames "file:line function", innermost first, from the FileNames,
    FunctionNames, FileLocations and StackFrames tables that head an HLO module's text."""
    tables: dict[str, dict[int, str]] = defaultdict(dict)
    section = None
    for line in hlo.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = line
            continue
        if line.startswith(("%", "ENTRY", "HloModule")) and section == "StackFrames":
            break
        m = re.match(r"(\d+) (.*)", line)
        if section and m:
            tables[section][int(m.group(1))] = m.group(2)
    files = {k: v.strip('"') for k, v in tables["FileNames"].items()}
    funcs = {k: v.strip('"') for k, v in tables["FunctionNames"].items()}
    field = lambda text, name: int(re.search(rf"{name}=(\d+)", text).group(1))
    locations = {
        k: f"{files[field(v, 'file_name_id')]}:{field(v, 'line')} {funcs[field(v, 'function_name_id')]}"
        for k, v in tables["FileLocations"].items()
    }
    frames = {}
    for k in tables["StackFrames"]:
        chain, frame, seen = [], k, set()
        while frame in tables["StackFrames"] and frame not in seen:
            seen.add(frame)
            text = tables["StackFrames"][frame]
            chain.append(locations[field(text, "file_location_id")])
            parent = re.search(r"parent_frame_id=(\d+)", text)
            frame = int(parent.group(1)) if parent else None
        frames[k] = chain
    return frames


def instructions(hlo: str) -> dict[str, dict]:
    """Every instruction of the module's text: name -> {op (the HLO opcode), op_name, frame}."""
    out = {}
    for m in re.finditer(r"^\s*(?:ROOT )?%([\w.\-]+) = \S+ ([\w\-]+)\((.*)$", hlo, re.MULTILINE):
        name, opcode, rest = m.groups()
        op_name = re.search(r'op_name="([^"]*)"', rest)
        frame = re.search(r"stack_frame_id=(\d+)", rest)
        out[name] = {
            "op": opcode,
            "op_name": op_name.group(1) if op_name else "",
            "frame": int(frame.group(1)) if frame else None,
        }
    return out


def trace_events(folder: Path) -> tuple[list[dict], dict[int, str], dict[tuple, str]]:
    """The complete ("X") events of the Perfetto trace under `folder`, the process names (pid ->)
    and the thread names ((pid, tid) ->)."""
    path = next(folder.rglob("perfetto_trace.json.gz"))
    with gzip.open(path) as f:
        data = json.load(f)
    events = data["traceEvents"] if isinstance(data, dict) else data
    meta = [e for e in events if e.get("ph") == "M"]
    processes = {e["pid"]: e["args"]["name"] for e in meta if e.get("name") == "process_name"}
    threads = {(e["pid"], e.get("tid")): e["args"]["name"] for e in meta if e.get("name") == "thread_name"}
    return [e for e in events if e.get("ph") == "X"], processes, threads


def per_instruction(events, processes, threads, names: dict[str, dict], repeats: int):
    """(instruction -> (us, events) per call, device kernels of no instruction -> us per call).
    On a GPU the instructions' time is read from the device's "XLA Ops" line alone (its kernels
    on the stream lines carry the same op: counting both would count twice)."""
    device = {pid for pid, name in processes.items() if "GPU" in name}
    ops_lines = {key for key, name in threads.items() if key[0] in device and name == "XLA Ops"}
    by_name, other, counts = defaultdict(float), defaultdict(float), defaultdict(int)
    for e in events:
        line = (e["pid"], e.get("tid"))
        hlo_op = (e.get("args") or {}).get("hlo_op") or e["name"]
        if hlo_op in names and (not ops_lines or line in ops_lines):
            by_name[hlo_op] += e.get("dur", 0.0)
            counts[hlo_op] += 1
        elif e["pid"] in device and "Stream" in threads.get(line, "") and hlo_op not in names:
            other[e["name"]] += e.get("dur", 0.0)
    rows = {k: (v / repeats, counts[k] / repeats) for k, v in by_name.items()}
    return rows, {k: v / repeats for k, v in other.items()}


# The decision step's parts, by the files and functions on an op's stack (its frames "file:line
# function", innermost first); the first part that matches wins, anything else is "rest".
PARTS = (
    ("IBS (the observation)", ("geometry/ibs.py", "geometry/ibs_warp.py"), ("observe",)),
    ("Q1 (the stop's grasp quality)", ("geometry/q1",), ()),
    ("physics (IK adapter, substeps)", ("env/control.py", "mujoco/mjx/"), ()),
)


def part_of(chain: list[str]) -> str:
    """The step part an op belongs to (PARTS)."""
    for part, files, functions in PARTS:
        for frame in chain:
            file, _, function = frame.partition(" ")
            if any(f in file for f in files) or any(f in function for f in functions):
                return part
    return "rest"


def project_frames(chain: list[str], keep: int = 2) -> str:
    """The innermost `keep` frames of the project (or MJX), short file names."""
    mine = [f for f in chain if any(p in f.split(":")[0] for p in PROJECT_FILES)]
    return " < ".join(f.split("/")[-1] for f in mine[:keep]) or (chain[0].split("/")[-1] if chain else "")


def build(args):
    cfg = overrides.apply_all({"env": train_env_config(args.points)}, args.sets)["env"]
    split = args.objects if args.objects in ("train", "test") else None
    objects = prepare_builtin(split=split, names=() if split else tuple(args.objects.split(",")), progress=False)
    env = GraspEnv(hands.load(args.hand), objects, cfg)
    obj = jnp.arange(args.envs) % len(objects)
    lat, lon, radius, roll = poses.random_angles(jax.random.PRNGKey(0), (args.envs,))
    state, _ = jax.jit(lambda lib, key: env.init(lib, key, obj, lat, lon, radius, roll))(
        env.library, jax.random.PRNGKey(1)
    )
    action = jax.random.uniform(jax.random.PRNGKey(2), (args.envs, ACTION_DIM), minval=-1, maxval=1).at[:, -1].set(-1)
    programs = {
        "step": (lambda lib, s, a: env.step(lib, s, a)[0], (env.library, state, action)),
        "act": (
            lambda lib, s, a: jax.vmap(env.act, in_axes=(None, 0, 0, 0))(lib, s.obj, s.data, a)[0],
            (env.library, state, action),
        ),
        "observe": (
            lambda lib, s: jax.vmap(env.observe, in_axes=(None, 0, 0, 0))(lib, s.obj, s.data, s.key),
            (env.library, state),
        ),
    }
    fn, fargs = programs[args.program]
    return jax.jit(fn), fargs, len(objects)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--hand", default="shadow")
    ap.add_argument("--objects", default="train", help="a split (train, test) or names")
    ap.add_argument("--envs", type=int, default=4096)
    ap.add_argument("--points", type=int, default=1024)
    ap.add_argument("--program", default="observe", choices=("step", "act", "observe"))
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--set", dest="sets", action="append", default=[], help="env.key=value (repeatable)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)

    fn, fargs, n_objects = build(args)
    t = time.perf_counter()
    compiled = fn.lower(*fargs).compile()
    compile_s = time.perf_counter() - t
    _, wall_s, _ = timed(fn, *fargs, repeats=args.repeats)
    hlo = compiled.as_text()
    names, frames = instructions(hlo), source_table(hlo)
    with tempfile.TemporaryDirectory() as folder:
        with jax.profiler.trace(folder, create_perfetto_trace=True):
            for _ in range(args.repeats):
                jax.block_until_ready(fn(*fargs))
        events, processes, threads = trace_events(Path(folder))
    rows, other = per_instruction(events, processes, threads, names, args.repeats)
    # a while loop's or a call's events hold the ops inside them: count only the leaves
    leaves = {k: v for k, v in rows.items() if names[k]["op"] not in ("while", "call", "conditional")}
    total = sum(us for us, _ in leaves.values()) or 1.0

    dev = jax.devices()[0]
    device = dev.device_kind if dev.platform != "cpu" else "CPU"
    lines = [
        f"# Kernel profile: `{args.program}`, {args.hand}, {args.envs} envs, N {args.points} ({device})",
        "",
        (
            f"- date {datetime.date.today()}, jax {jax.__version__}, device {device}; command "
            f"`python experiments/bench/kernel_profile.py {' '.join(argv if argv is not None else sys.argv[1:])}`"
        ),
        (
            f"- {n_objects} objects; compile {compile_s:.1f} s; wall {wall_s * 1e3:.1f} ms a call (no profiler); "
            f"the ops below sum to {total / 1e3:.1f} ms a call (they may overlap on the device)"
        ),
        "",
        "| op | kind | ms a call | share | calls | JAX op | source (innermost first) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, (us, calls) in sorted(leaves.items(), key=lambda kv: -kv[1][0])[: args.top]:
        info = names[name]
        where = project_frames(frames.get(info["frame"], [])) if info["frame"] is not None else ""
        op_name = info["op_name"].split("/")[-1][:40]
        lines.append(
            f"| `{name}` | {info['op']} | {us / 1e3:.2f} | {us / total:.1%} | {calls:g} | {op_name} | {where} |"
        )
    by_part = defaultdict(float)
    for name, (us, _) in leaves.items():
        frame = names[name]["frame"]
        by_part[part_of(frames.get(frame, [])) if frame is not None else "rest"] += us
    lines += ["", "The same time by the step's part (the functions on each op's stack):", ""]
    lines += ["| part | ms a call | share |", "|---|---|---|"]
    for part, us in sorted(by_part.items(), key=lambda kv: -kv[1]):
        lines.append(f"| {part} | {us / 1e3:.2f} | {us / total:.1%} |")
    by_source = defaultdict(float)
    for name, (us, _) in leaves.items():
        frame = names[name]["frame"]
        by_source[project_frames(frames.get(frame, []), keep=1) if frame is not None else "(no source)"] += us
    lines += ["", "The same time by the innermost project source line:", ""]
    lines += ["| source | ms a call | share |", "|---|---|---|"]
    for where, us in sorted(by_source.items(), key=lambda kv: -kv[1])[: args.top]:
        lines.append(f"| {where} | {us / 1e3:.2f} | {us / total:.1%} |")
    if other:
        lines += ["", "Device kernels of no XLA instruction (e.g. Warp's, inside its FFI calls):", ""]
        lines += ["| kernel | ms a call |", "|---|---|"]
        for name, us in sorted(other.items(), key=lambda kv: -kv[1])[:10]:
            lines.append(f"| `{name[:60]}` | {us / 1e3:.2f} |")
    text = "\n".join(lines) + "\n"
    out = (
        args.out
        or REPO / "experiments" / "results" / f"kernel_profile_{args.program}_{device.lower().replace(' ', '_')}.md"
    )
    out.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
