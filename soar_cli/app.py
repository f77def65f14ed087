"""The `soar` command line: one Typer app, each command in its own module (`run_cmd`, `experts_cmd`,
`inspect_cmd`, `report_cmd`, `tune_cmd`; `common` holds what they share). Only what --help
needs is imported here (torch, gymnasium and numpy take a second to import): each command
imports the rest of soar_core when it runs."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from soar_cli import experts_cmd, inspect_cmd, report_cmd, run_cmd, tune_cmd
from soar_cli.common import err, out  # noqa: F401 - out: the console tests widen
from soar_core.errors import SoarError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="soar: run, sweep and report optimistic imitation learning (IL-SOAR).")
app.command()(run_cmd.run)
app.command("collect-experts")(experts_cmd.collect_experts)
app.command("list")(inspect_cmd.list_)
app.command()(report_cmd.report)
app.command()(inspect_cmd.status)
app.command("eval")(inspect_cmd.eval_)
app.command()(inspect_cmd.logs)
app.command()(inspect_cmd.show)
app.command()(tune_cmd.tune)
app.command("analyze", help="Same as `soar report`.")(report_cmd.report)


def _version(value: bool) -> None:
    if value:
        from soar_core.runs.provenance import git_state, version

        git = git_state()
        where = f" (git {git['commit'][:12]}{', dirty' if git['dirty'] else ''})" if git else ""
        print(f"soar {version()}{where}")
        raise typer.Exit()


@app.callback()
def _root(version: Annotated[bool, typer.Option(
        "--version", callback=_version, is_eager=True, help="print soar's version and exit")
        ] = False) -> None:
    """soar: run, sweep and report optimistic imitation learning (IL-SOAR)."""


def main() -> None:
    try:
        app()
    except SoarError as e:  # anything raised outside a command body
        err.print(f"error: {e}")
        sys.exit(e.exit_code)


if __name__ == "__main__":
    main()
