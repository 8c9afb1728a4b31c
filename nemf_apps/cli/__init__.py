"""The ``nemf`` command line. Each group of commands lives in its own module; this one assembles them."""

from __future__ import annotations

import typer

from nemf_apps.cli import bench, convert, data, db, info, serve, tasks, train, viz, worker

app = typer.Typer(
    name="nemf",
    help="Neural Motion Fields: motion data, models and motion tasks. The model's tasks need a humanoid "
    "rig that maps onto its joints (a preset or --rig map.json); reading, writing and `nemf fit` take any "
    "skeleton.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
app.add_typer(data.app, name="data")
app.add_typer(train.app, name="train")
app.add_typer(bench.app, name="bench")
app.add_typer(db.app, name="db")
app.command("convert")(convert.convert)
app.command("info")(info.info)
app.command("rigs")(info.rigs)
app.command("reconstruct")(tasks.reconstruct)
app.command("inbetween")(tasks.inbetween)
app.command("sample")(tasks.sample)
app.command("interpolate")(tasks.interpolate)
app.command("compose")(tasks.compose)
app.command("fit")(tasks.fit)
app.command("serve")(serve.serve)
app.command("worker")(worker.worker)
app.command("latent-map")(viz.latent_map)
app.command("plot")(viz.plot)


def main() -> None:
    app()


__all__ = ["app", "main"]
