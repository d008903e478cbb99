"""Kernels per loop body of the CLI's compiled iteration: what a small-batch step costs on a GPU,
where each kernel launch takes microseconds whatever its work.

    python experiments/count_kernels.py --preset paper --num-seeds 5
    python experiments/count_kernels.py --preset fast --dump /tmp/fast_hlo.txt

Compiles `runner._seed_fns`'s step (what `python -m uav_rl.train` runs) for the preset and
parses the optimised HLO: for the entry computation and each while loop's body and condition
(nested as they run), the instructions that launch work on the device (fusions, library calls
such as cuBLAS GEMMs, copies, sorts, ...; not parameters, tuples, bitcasts or constants), by
opcode, with the loops inside it listed under it. Prints the tree and writes it as JSON with
provenance (--out, default experiments/results/count_kernels_<preset>_<device>.json).
"""

from __future__ import annotations

import argparse
import collections
import os
import re

NOT_KERNELS = {
    "parameter",
    "get-tuple-element",
    "tuple",
    "bitcast",
    "constant",
    "after-all",
    "partition-id",
    "replica-id",
    "opt-barrier",
    "add-dependency",
    "while",
    "conditional",
    "call",
}
_HEADER = re.compile(r"^(?:ENTRY\s+)?%?([\w.\-]+)\s*\(.*\{\s*$|^(?:ENTRY\s+)?%?([\w.\-]+)\s*\{\s*$")
_OPCODE = re.compile(r"=\s*(?:\(.*?\)|\S+)\s+([a-z][\w\-]*)\(")
_CALLS = re.compile(r"\b(body|condition|true_computation|false_computation|to_apply)=%?([\w.\-]+)")
_BRANCHES = re.compile(r"branch_computations=\{([^}]*)\}")


def parse(text: str) -> tuple[dict[str, list[str]], str]:
    """{computation name: its instruction lines}, and the entry computation's name."""
    comps: dict[str, list[str]] = {}
    entry, current = None, None
    for line in text.splitlines():
        if current is None:
            m = _HEADER.match(line.strip()) if not line.startswith(" ") else None
            if m:
                current = m.group(1) or m.group(2)
                comps[current] = []
                if line.startswith("ENTRY"):
                    entry = current
            continue
        if line.strip() == "}":
            current = None
        elif "=" in line:
            comps[current].append(line.strip())
    if entry is None:
        raise ValueError("no ENTRY computation in the HLO text")
    return comps, entry


def opcode(line: str) -> str | None:
    m = _OPCODE.search(line)
    return m.group(1) if m else None


def tree(comps: dict[str, list[str]], name: str, role: str = "entry") -> dict:
    """Kernels of computation `name` by opcode, and the loops and branches it runs."""
    kernels: collections.Counter = collections.Counter()
    children = []
    for line in comps[name]:
        op = opcode(line)
        if op is None:
            continue
        if op not in NOT_KERNELS:
            kind = op
            if op == "custom-call":
                target = re.search(r'custom_call_target="([^"]+)"', line)
                kind = f"custom-call:{target.group(1) if target else '?'}"
            kernels[kind] += 1
        if op in ("while", "conditional", "call"):
            called = dict((k, v) for k, v in _CALLS.findall(line))
            for key in ("condition", "body", "true_computation", "false_computation", "to_apply"):
                if key in called and called[key] in comps:
                    children.append(tree(comps, called[key], f"{op}.{key}"))
            branches = _BRANCHES.search(line)
            if branches:
                for b in branches.group(1).split(","):
                    b = b.strip().lstrip("%")
                    if b in comps:
                        children.append(tree(comps, b, f"{op}.branch"))
    return {
        "computation": name,
        "role": role,
        "kernels": sum(kernels.values()),
        "by_opcode": dict(kernels.most_common()),
        "children": children,
    }


def show(node: dict, depth: int = 0) -> None:
    ops = ", ".join(f"{k} {v}" for k, v in list(node["by_opcode"].items())[:6])
    print(
        f"{'  ' * depth}{node['role']:<18} {node['kernels']:4d} kernels  {node['computation']}"
        f"  ({ops})"
    )
    for c in node["children"]:
        show(c, depth + 1)


def compiled_step_text(preset_name: str, num_seeds: int) -> str:
    import jax

    import uav_rl
    from uav_rl.ppo import runner
    from uav_rl.ppo.config import preset

    config = preset(preset_name).replace(num_seeds=num_seeds)
    trainer = runner.make_trainer(config, uav_rl.make_env())
    init, step = runner._seed_fns(trainer, num_seeds)
    abstract = jax.eval_shape(init, runner._seed_keys(config))
    return step.lower(abstract).compile().as_text()


def main():
    from uav_rl import provenance

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--preset", default="paper")
    p.add_argument("--num-seeds", type=int, default=5)
    p.add_argument("--hlo", default=None, help="parse this HLO text file instead of compiling")
    p.add_argument("--dump", default=None, help="also write the compiled HLO text here")
    p.add_argument("--out", default=None)
    args = p.parse_args()
    if args.hlo:
        with open(args.hlo) as f:
            text = f.read()
    else:
        text = compiled_step_text(args.preset, args.num_seeds)
    if args.dump:
        with open(args.dump, "w") as f:
            f.write(text)
    comps, entry = parse(text)
    root = tree(comps, entry)
    show(root)
    out = args.out or os.path.join(
        os.path.dirname(__file__),
        "results",
        f"count_kernels_{args.preset}_{provenance.device_slug()}.json",
    )
    result = {**provenance.provenance(), "preset": args.preset, "num_seeds": args.num_seeds}
    provenance.write_result(out, {**result, "tree": root})
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
