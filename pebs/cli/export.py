"""``pebs-export RUN [--out DIR]``: a trained run's players as only what they need to act
(:mod:`pebs.checkpoints`: safetensors weights and a ``player.json``), from its latest checkpoint;
``DIR`` defaults to ``RUN/player``. ``pursuer.checkpoint=DIR`` then plays it anywhere a run
dir is accepted (``pebs-eval``, ``pebs-tables``, ``pebs-exploit``, ``pebs-demo``)."""

from __future__ import annotations

import argparse
from pathlib import Path

from pebs.cli.common import user_errors_are_one_line


@user_errors_are_one_line
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="pebs-export", description=__doc__.split("\n")[0])
    parser.add_argument("run", help="a pebs-train run dir (or one of its checkpoints/epoch-* dirs)")
    parser.add_argument("--out", default=None, help="the player directory to write (default: RUN/player)")
    args = parser.parse_args(argv)
    from pebs.checkpoints import read_player, resolve_checkpoint, run_of
    from pebs.export import export_run

    out = Path(args.out) if args.out else run_of(resolve_checkpoint(args.run)) / "player"
    export_run(args.run, out)
    meta = read_player(out)
    sides = ", ".join(f"{side} {player['algo']['name']}" for side, player in sorted(meta["players"].items()))
    size = sum(f.stat().st_size for f in out.iterdir()) / 1e6
    print(
        f"wrote {out} ({sides}; epoch {meta.get('epoch')}, train seed {meta.get('train_seed')}, "
        f"commit {meta.get('commit')}; {size:.2f} MB)"
    )


if __name__ == "__main__":
    main()
