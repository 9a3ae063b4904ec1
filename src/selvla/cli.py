"""`selvla <verb> ...`: the one command line. Each verb lives in its part's `cli` module.

A verb's module is imported only when that verb runs, so `selvla --help` stays instant.
"""

import importlib
import sys

from selvla.core.errors import SelvlaError, check_name

VERBS = {
    "sim": ("selvla.sim.cli", "render expert episodes of the simulated work cell"),
    "collect": ("selvla.data.collect_cli", "record expert demonstrations as a LeRobot dataset"),
    "data": ("selvla.data.cli", "inspect a dataset: info, view"),
    "label": ("selvla.labeling.cli", "label camera importance with a VLM; compare; perturb"),
    "train": ("selvla.train.cli", "train a policy preset"),
    "eval": ("selvla.eval.cli", "closed-loop evaluation of a trained run"),
    "explain": ("selvla.eval.explain_cli", "where a run's router looks: saliency figure, video"),
    "serve": ("selvla.serve.cli", "serve a run's policy over websockets (openpi's protocol)"),
    "bench": ("selvla.core.bench", "run a benchmark in benchmarks/ and write results/*.json"),
    "demo": ("selvla.demo", "the main job: collect, label, train, evaluate, report"),
}


def usage() -> str:
    lines = ["usage: selvla <verb> [options]", "", "verbs:"]
    lines += [f"  {verb:<8} {about}" for verb, (_, about) in VERBS.items()]
    lines += ["", "`selvla <verb> --help` for the options of a verb."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    try:
        verb = check_name("verb", argv[0], VERBS)
        module = importlib.import_module(VERBS[verb][0])
        return int(module.main(argv[1:]) or 0)
    except SelvlaError as error:
        print(f"selvla {argv[0]}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
