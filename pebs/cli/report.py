"""``pebs-report DIR``: one self-contained HTML page of a pebs-tables run or any runs/ folder
(:mod:`pebs.report`); ``--out FILE`` writes it elsewhere than ``DIR/report.html``."""

from __future__ import annotations

import argparse

from pebs.cli.common import user_errors_are_one_line


@user_errors_are_one_line
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="pebs-report", description=__doc__.split("\n")[0])
    parser.add_argument("dir", help="a pebs-tables run dir (runs/tables/III_quick) or any folder of runs")
    parser.add_argument("--out", default=None, help="the HTML file to write (default: DIR/report.html)")
    args = parser.parse_args(argv)
    from pebs.report import build_report

    print(f"wrote {build_report(args.dir, args.out)}")


if __name__ == "__main__":
    main()
