"""``nemf bench sample``: FID, diversity, foot skating and root speed of prior samples (docs/benchmarks.md section 4)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors


def _cell(stat: dict[str, float] | None, digits: int = 2) -> str:
    return "n/a" if stat is None else f"{stat['mean']:.{digits}f} ± {stat['std']:.{digits}f}"


def format_table(res: dict) -> list[str]:
    """The result of ``benchmark_sampling`` as markdown lines. A split against itself is the floor at
    this sample size: two disjoint random subsets of it."""
    n, ref, refs = res["count"], res["reference"], res["references"]
    fid, clips = res["fid"], res["clips"]
    against = " and ".join(f"{n} random {r} clips (of {clips[r]})" for r in refs)
    lines = [
        f"synthesis: {n} prior samples per seed, {res['seeds']} seeds, against {against}; "
        f"features: {res['feature_dim']}-d feature auto-encoder latents; mean ± std over seeds",
        "| set | " + " | ".join(f"FID vs {r} clips" for r in refs) + " |",
        "|---" * (len(refs) + 1) + "|",
        f"| prior samples ({n}) | " + " | ".join(_cell(fid.get(f"samples_vs_{r}")) for r in refs) + " |",
    ]
    for s in ("train", "val", "test"):
        cells = [
            _cell(fid.get(f"{s}_vs_{r}"))
            + (f" (floor, {res['halves'][r]} / {res['halves'][r]})" if s == r else "")
            for r in refs
        ]
        if any(not c.startswith("n/a") for c in cells):
            lines.append(f"| {s} clips ({n}) | " + " | ".join(cells) + " |")
    div, skate, speed = res["diversity"], res["foot_skating_cm"], res["root_speed"]
    ratio = "n/a" if res["root_speed_ratio"] is None else f"{res['root_speed_ratio']:.2f}x"
    lines += [
        "",
        "| motions | diversity | foot skating (cm/frame) | root speed (m/s) |",
        "|---|---|---|---|",
        f"| prior samples | {_cell(div['samples'])} | {_cell(skate['samples'], 3)} | {_cell(speed['samples'])} |",
        f"| {ref} clips | {_cell(div[ref])} | {_cell(skate[ref], 3)} | {_cell(speed[ref])} |",
        f"samples move at {ratio} of the {ref} clips' mean root speed",
    ]
    return lines


def sample(
    data: Annotated[
        Path, typer.Option(help="dataset folder from `nemf data build`", exists=True, file_okay=False)
    ] = Path("cache/bandai"),
    checkpoint: Annotated[
        Path | None, typer.Option(help="NeMF checkpoint (default: the bundled model)")
    ] = None,
    feature_ae: Annotated[
        Path | None, typer.Option(help="feature auto-encoder checkpoint (default: the bundled one)")
    ] = None,
    count: Annotated[int, typer.Option(min=2, help="samples and test clips per seed")] = 100,
    seeds: Annotated[int, typer.Option(min=1, help="number of seeds (0 .. seeds - 1)")] = 20,
    reference: Annotated[
        str, typer.Option(help="split the samples are measured against (train, val or test)")
    ] = "test",
    threads: Annotated[int | None, typer.Option(help="torch CPU threads")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
) -> None:
    """FID and diversity of prior samples in feature auto-encoder latents, and their foot skating and root speed, against test clips."""
    import torch

    from nemf_apps.bench.sample import benchmark_sampling
    from nemf_apps.cli.bench import cpu_header
    from nemf_apps.fid.checkpoint import load_feature_ae
    from nemf_core.data.dataset import DatasetFolder
    from nemf_core.model.checkpoint import load_checkpoint

    cpu_header(err=as_json)
    if threads:
        torch.set_num_threads(threads)
    with user_errors():
        res = benchmark_sampling(
            load_checkpoint(checkpoint),
            load_feature_ae(feature_ae),
            DatasetFolder(data),
            count,
            seeds,
            reference,
        )
    typer.echo(json.dumps(res) if as_json else "\n".join(format_table(res)))
