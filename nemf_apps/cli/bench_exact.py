"""``nemf bench exact``: whether a request's answer depends on what else the server does
(``nemf_apps.bench.batch_exact``). Against ``--url``, or a ``nemf serve`` of its own (the bundled model,
``--workers`` workers on one thread each) started for the run."""

from __future__ import annotations

from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors


def exact(
    rounds: Annotated[int, typer.Option(min=1, help="rounds of requests posted together")] = 20,
    jobs: Annotated[int, typer.Option(min=2, max=8, help="requests posted together in each round")] = 4,
    pool: Annotated[int, typer.Option(min=2, help="distinct requests the rounds choose from")] = 8,
    url: Annotated[
        str | None, typer.Option(help="a running server's base URL (default: start one for the run)")
    ] = None,
    api_key: Annotated[str | None, typer.Option(help="the server's API key, if it has one")] = None,
    workers: Annotated[int, typer.Option(min=1, help="workers of the server started for the run")] = 2,
    seed: Annotated[int, typer.Option(help="random seed of the requests and the rounds")] = 0,
    iterations: Annotated[
        int | None, typer.Option(min=0, help="each request's iterations (default: the model's)")
    ] = None,
) -> None:
    """Post each in-betweening of a pool alone, then ROUNDS rounds of JOBS of them at once (mixed
    lengths and rigs, whole, partial and root-only keys): every answer must be, byte for byte, its
    answer alone. Prints each round and a summary line; exits 1 if any answer differed."""
    from nemf_apps.bench.batch_exact import exactness_rounds
    from nemf_apps.cli.bench import cpu_header

    cpu_header()
    with user_errors():
        if url is None:
            from nemf_apps.bench.service_load import served

            with served(workers, queue_limit=64, threads_per_worker=1) as base:
                typer.echo(f"server: {base}, {workers} workers on one thread each, the bundled model")
                results, alone_s = exactness_rounds(
                    base, rounds, jobs, pool, seed, api_key, log=typer.echo, iterations=iterations
                )
        else:
            results, alone_s = exactness_rounds(
                url, rounds, jobs, pool, seed, api_key, log=typer.echo, iterations=iterations
            )
    answers = sum(len(r.equal) for r in results)
    equal = sum(sum(r.equal) for r in results)
    worst = max(max(r.root_cm) for r in results)
    typer.echo(
        f"{equal}/{answers} answers in {len(results)} rounds of {jobs} equal to their answers alone "
        f"(largest root difference {worst:.2e} cm; {alone_s:.2f} s a request alone)"
    )
    if equal != answers:
        raise typer.Exit(1)
