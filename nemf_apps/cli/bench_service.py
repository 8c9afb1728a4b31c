"""``nemf bench service``: load benchmark of the HTTP service (``nemf_apps.bench.service_load``).

With ``--backend sqlite,postgres`` it runs everything once per backend and prints each backend's tables,
then a table of both backends' jobs per minute and latency percentiles side by side.

It prints one markdown table per worker count (a row per job kind and one for all kinds, per
concurrency), then how throughput grows from the first to the last worker count, when the queue first
filled, and whether every accepted job completed. With ``--hostile`` those come from the steps without
hostile clients, and a further table puts each step without and with them side by side: job throughput,
``/health/live`` latency percentiles and what became of the hostile clients; with ``--hostile
refusals=N``, a table of the inputs refused at the door first (``nemf_apps.bench.refusals``).
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Annotated

import typer

from nemf_apps.cli.errors import user_errors
from nemf_core.optimization.iterations import DEFAULT_ITERATIONS

DEFAULT_DURATION_S = 30.0
COLUMNS = [  # (header, row key, format)
    ("clients", "clients", "{}"), ("kind", "kind", "{}"), ("req/s", "req_per_s", "{:.2f}"),
    ("jobs/min", "jobs_per_min", "{:.1f}"), ("p50 (s)", "p50_s", "{:.2f}"), ("p95 (s)", "p95_s", "{:.2f}"),
    ("p99 (s)", "p99_s", "{:.2f}"), ("max queue", "max_queue", "{:.0f}"), ("429s", "rejected_429", "{}"),
    ("5xx", "http_5xx", "{}"), ("other errors", "other_errors", "{}"), ("accepted", "accepted", "{}"),
    ("completed", "completed", "{}"), ("failed", "failed", "{}"), ("lost", "lost", "{}"),
]  # fmt: skip
HOSTILE_COLUMNS = [  # (header, row key, format) of the "all" rows, with and without hostile clients
    ("workers", "workers", "{}"), ("clients", "clients", "{}"), ("hostile", "hostile", "{}"),
    ("jobs/min", "jobs_per_min", "{:.1f}"), ("p50 job (s)", "p50_s", "{:.2f}"),
    ("health p50 (ms)", "health_p50_ms", "{:.1f}"), ("health p95 (ms)", "health_p95_ms", "{:.1f}"),
    ("health p99 (ms)", "health_p99_ms", "{:.1f}"), ("health max (ms)", "health_max_ms", "{:.1f}"),
    ("health probes", "health_probes", "{}"), ("health failed", "health_failures", "{}"),
    ("slow conns", "slow_opened", "{}"), ("slow cut", "slow_cut", "{}"),
    ("cut after (s)", "slow_cut_p50_s", "{:.1f}"), ("invalid posts", "invalid_posts", "{}"),
    ("invalid 4xx", "invalid_4xx", "{}"), ("invalid unanswered", "invalid_no_answer", "{}"),
    ("invalid p50 (s)", "invalid_p50_s", "{:.2f}"),
    ("5xx", "http_5xx", "{}"), ("invalid 5xx", "invalid_5xx", "{}"),
]  # fmt: skip


def _cell(row: dict, key: str, fmt: str) -> str:
    value = row.get(key)
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return fmt.format(value)


def markdown_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> list[str]:
    """Markdown lines: a header of ``columns`` and one line per row."""
    lines = ["| " + " | ".join(h for h, _, _ in columns) + " |", "|---" * len(columns) + "|"]
    return lines + ["| " + " | ".join(_cell(r, k, f) for _, k, f in columns) + " |" for r in rows]


def step_table(rows: list[dict]) -> list[str]:
    """Markdown lines: one row per (clients, kind) of one worker count."""
    return markdown_table(rows, COLUMNS)


def hostile_table(rows: list[dict]) -> list[str]:
    """Markdown lines: the ``all`` row of each step that ran the health prober, without and with the
    hostile clients."""
    return markdown_table([r for r in rows if r["kind"] == "all" and "hostile" in r], HOSTILE_COLUMNS)


def hostile_findings(rows: list[dict]) -> list[str]:
    """For each step with hostile clients: throughput and ``/health/live`` p99 and max, against the same
    step without them, in words."""
    totals = [r for r in rows if r["kind"] == "all" and "hostile" in r]
    calm = {(r["workers"], r["clients"]): r for r in totals if r["hostile"] == "none"}
    lines = []
    for r in (r for r in totals if r["hostile"] != "none"):
        base = calm.get((r["workers"], r["clients"]))
        if base is None:
            continue
        ratio = r["jobs_per_min"] / base["jobs_per_min"] if base["jobs_per_min"] > 0 else float("nan")
        lines.append(
            f"{r['workers']} worker(s), {r['clients']} client(s), hostile {r['hostile']}: jobs/min "
            f"{r['jobs_per_min']:.1f} vs {base['jobs_per_min']:.1f} (x{ratio:.2f}); /health/live p99 "
            f"{r['health_p99_ms']:.1f} vs {base['health_p99_ms']:.1f} ms, max {r['health_max_ms']:.1f} vs "
            f"{base['health_max_ms']:.1f} ms, {r['health_failures']} of {r['health_probes']} probes failed"
        )
    return lines


def scaling_table(rows: list[dict], workers: list[int]) -> list[str]:
    """Markdown lines: jobs per minute by clients and kind for each worker count, and last / first."""
    by = {(r["workers"], r["clients"], r["kind"]): r["jobs_per_min"] for r in rows}
    keys = list(dict.fromkeys((r["clients"], r["kind"]) for r in rows))
    head = (
        ["clients", "kind"]
        + [f"jobs/min, {w} worker(s)" for w in workers]
        + [f"{workers[-1]} vs {workers[0]}"]
    )
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for clients, kind in keys:
        rates = [by.get((w, clients, kind), float("nan")) for w in workers]
        ratio = rates[-1] / rates[0] if rates[0] > 0 else float("nan")
        cells = (
            [str(clients), kind]
            + [f"{x:.1f}" for x in rates]
            + ["-" if math.isnan(ratio) else f"x{ratio:.2f}"]
        )
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def backend_table(rows: list[dict], backends: list[str]) -> list[str]:
    """Markdown lines: per worker count and clients (the ``all`` rows without hostile clients), each
    backend's jobs per minute and latency percentiles side by side."""
    calm = [r for r in rows if r["kind"] == "all" and r.get("hostile", "none") == "none"]
    by = {(r["backend"], r["workers"], r["clients"]): r for r in calm}
    stats = (("jobs/min", "jobs_per_min", "{:.1f}"), ("p50 (s)", "p50_s", "{:.2f}"),
             ("p95 (s)", "p95_s", "{:.2f}"), ("p99 (s)", "p99_s", "{:.2f}"))  # fmt: skip
    head = ["workers", "clients"] + [f"{b} {h}" for b in backends for h, _, _ in stats]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for w, c in dict.fromkeys((r["workers"], r["clients"]) for r in calm):
        cells = [str(w), str(c)]
        for b in backends:
            row = by.get((b, w, c), {})
            cells += [_cell(row, key, fmt) for _, key, fmt in stats]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def findings(rows: list[dict], workers: list[int]) -> list[str]:
    """When the queue first filled (the fewest clients with a 429) and the job accounting, in words."""
    totals = [r for r in rows if r["kind"] == "all"]
    full = []
    for w in workers:
        hit = [r["clients"] for r in totals if r["workers"] == w and r["rejected_429"] > 0]
        full.append(
            f"{w} worker(s): "
            + (
                f"{min(hit)} clients"
                if hit
                else f"not full up to {max(r['clients'] for r in totals if r['workers'] == w)} clients"
            )
        )
    count = {k: sum(r[k] for r in totals) for k in ("accepted", "completed", "failed", "lost", "http_5xx")}
    every = "yes" if count["accepted"] == count["completed"] else "no"
    return [
        f"queue first full (429s) at: {'; '.join(full)}",
        (
            f"accepted {count['accepted']}, completed {count['completed']}, failed {count['failed']}, "
            f"lost {count['lost']} (every accepted job completed: {every}); 5xx answers: {count['http_5xx']}"
        ),
    ]


def _ints(text: str, what: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise ValueError(f"{what} must be comma-separated whole numbers, got {text!r}") from None
    if not values or min(values) < 1:
        raise ValueError(f"{what} must be positive whole numbers, got {text!r}")
    return values


def _write_csv(rows: list[dict], path: Path) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def _print_tables(
    rows: list[dict], workers: list[int], duration: float | None, requests: int | None, mix: str
) -> None:
    """The step tables, scaling and findings of the steps without hostile clients, then the hostile
    table and its findings when there are hostile rows."""
    hostile = [r for r in rows if r.get("hostile", "none") != "none"]
    _print_calm([r for r in rows if r.get("hostile", "none") == "none"], workers, duration, requests, mix)
    if hostile:
        typer.echo("\nwithout and with hostile clients (the health prober in both)")
        for line in [*hostile_table(rows), "", *hostile_findings(rows)]:
            typer.echo(line)


def _print_refusals(rows: list[dict]) -> list[dict]:
    """Print the refusal rows' table and findings (``--hostile refusals=N``), if any; the other rows."""
    from nemf_apps.bench.refusals import refusal_findings, refusal_table, split_refusals

    refusals, rows = split_refusals(rows)
    if refusals:
        typer.echo("\nhostile inputs the service must refuse at the door, each posted to a fresh server")
        for line in [*refusal_table(refusals), "", *refusal_findings(refusals)]:
            typer.echo(line)
    return rows


def _print_calm(
    rows: list[dict], workers: list[int], duration: float | None, requests: int | None, mix: str
) -> None:
    bound = f"{duration:g} s" if duration is not None else ""
    bound += (" or " if bound and requests else "") + (f"{requests} submissions" if requests else "")
    for w in workers:
        mine = [r for r in rows if r["workers"] == w]
        first = mine[0]
        threads = first["threads_per_worker"] or "1 (the default)"
        typer.echo(
            f"\n{w} worker(s) of {threads} thread(s), queue limit {first['queue_limit']}, {bound} per step, mix {mix}; in-betweening "
            f"{first['iterations'] if first['iterations'] is not None else 'the model default'} iterations, "
            f"{first['keyframes']} keyframes over {first['frames']} frames"
        )
        for line in step_table(mine):
            typer.echo(line)
    if len(workers) > 1:
        typer.echo(f"\nthroughput from {workers[0]} to {workers[-1]} worker(s)")
        for line in scaling_table(rows, workers):
            typer.echo(line)
    typer.echo("")
    for line in findings(rows, workers):
        typer.echo(line)


def service(
    workers: Annotated[
        str, typer.Option(help="comma-separated worker counts, one fresh server each")
    ] = "1,2",
    backend: Annotated[
        str,
        typer.Option(
            help="comma-separated job backends, side by side: sqlite (nemf serve and its local pool) and/or "
            "postgres (an API replica and `nemf worker`s on a throwaway PostgreSQL started from the "
            "initdb/pg_ctl on PATH)"
        ),
    ] = "sqlite",
    concurrency: Annotated[
        str, typer.Option(help="comma-separated numbers of concurrent clients, one step each")
    ] = "1,2,4,8",
    duration: Annotated[
        float | None,
        typer.Option(
            min=0.1,
            help=f"seconds of submissions per step (default {DEFAULT_DURATION_S:g} unless --requests)",
        ),
    ] = None,
    requests: Annotated[
        int | None, typer.Option(min=1, help="submissions per step, all clients together (429s count)")
    ] = None,
    iterations: Annotated[
        int | None,
        typer.Option(
            min=0,
            help="TTO iterations per in-betweening job; --default-iterations leaves the count out, so the "
            f"service uses the model's (its keyframe encoder's, else {DEFAULT_ITERATIONS})",
        ),
    ] = 50,
    default_iterations: Annotated[
        bool, typer.Option("--default-iterations", help="send no iteration count: the model's default")
    ] = False,
    queue_limit: Annotated[
        int, typer.Option(min=1, help="the server's NEMF_QUEUE_LIMIT; small, so that the queue fills")
    ] = 4,
    mix: Annotated[
        str, typer.Option(help="job kinds and weights each client cycles through, e.g. sample=3,inbetween=1")
    ] = "sample=1,inbetween=1",
    keyframes: Annotated[
        int, typer.Option(min=1, help="keyframes per in-betweening job (poses of a sampled motion)")
    ] = 4,
    frames: Annotated[
        int | None,
        typer.Option(min=1, help="in-betweening length in frames (default: the model's clip length)"),
    ] = None,
    checkpoint: Annotated[
        Path | None, typer.Option(help="checkpoint to serve (default: the bundled model)")
    ] = None,
    threads_per_worker: Annotated[
        int | None,
        typer.Option(min=1, help="the server's NEMF_THREADS_PER_WORKER (default: the server's, 1)"),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="print the rows as JSON instead of tables")] = False,
    csv_path: Annotated[
        Path | None, typer.Option("--csv", help="also write the rows to this CSV file")
    ] = None,
    client_latency: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="instead of the load steps: time this many LAFAN1-style in-betweenings (10 context frames "
            "and a target, --frames long, default 41) from the client's side on one worker",
        ),
    ] = None,
    hostile: Annotated[
        str | None,
        typer.Option(
            help="also run each step with hostile clients beside the closed-loop ones, e.g. "
            "slow=20,invalid=4,refusals=3: connections sending a request head a byte a second, clients "
            "posting ~1 MB invalid bodies (both runs time GET /health/live every 0.2 s); refusals=N posts "
            "each input the service must refuse at the door (huge rig maps, results, End Sites) N times "
            "to each fresh server first, timing each refusal and its answer's size"
        ),
    ] = None,
) -> None:
    """Load benchmark: a `nemf serve` per worker count, driven over loopback by closed-loop clients
    submitting sampling and in-betweening jobs at each concurrency (docs/benchmarks.md section 6)."""
    from nemf_apps.bench.hostile import parse_hostile
    from nemf_apps.bench.service_load import LoadConfig, benchmark_service, parse_backends, parse_mix
    from nemf_apps.cli.bench import cpu_header

    cpu_header(err=as_json)
    if client_latency is not None:
        from nemf_apps.bench.service_load import client_latency as measure

        try:
            r = measure(
                client_latency,
                frames or 41,
                None if default_iterations else iterations,
                checkpoint,
                threads_per_worker,
            )
        except RuntimeError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(1) from None
        if as_json:
            typer.echo(json.dumps(r))
            return
        n = r["iterations"] if r["iterations"] is not None else "the model's default"
        typer.echo(
            f"in-betweening over HTTP, {r['frames']} frames (10 context frames and a target), {n} iterations, "
            f"one worker of {threads_per_worker or 1} thread(s): client {r['client_s']:.2f} s (median of "
            f"{len(r['runs_s'])}: "
            + ", ".join(f"{x:.2f}" for x in r["runs_s"])
            + f"), server {r['server_s']:.2f} s"
        )
        return

    with user_errors():
        worker_counts, clients = _ints(workers, "--workers"), _ints(concurrency, "--concurrency")
        backends = parse_backends(backend)
        if duration is None and requests is None:
            duration = DEFAULT_DURATION_S
        hostile_mix = None if hostile is None else parse_hostile(hostile)
        load = LoadConfig(
            duration_s=duration,
            requests=requests,
            mix=parse_mix(mix),
            iterations=None if default_iterations else iterations,
            hostile=hostile_mix,
        )
    try:
        rows = benchmark_service(
            worker_counts,
            clients,
            load,
            queue_limit,
            checkpoint,
            keyframes,
            frames,
            threads_per_worker,
            progress=lambda msg: typer.echo(msg, err=True),
            backends=backends,
        )
    except RuntimeError as exc:  # the server did not start, or a warm-up job failed
        typer.echo(f"error: {exc}", err=True)
        raise typer.Exit(1) from None
    if csv_path is not None:
        _write_csv(rows, csv_path)
    if as_json:
        typer.echo(json.dumps(rows))
        return
    rows = _print_refusals(rows)
    if len(backends) == 1:
        _print_tables(rows, worker_counts, duration, requests, mix)
        return
    for name in backends:
        typer.echo(f"\n## backend {name}")
        _print_tables([r for r in rows if r["backend"] == name], worker_counts, duration, requests, mix)
    typer.echo(f"\nbackends side by side (all kinds): {', '.join(backends)}")
    for line in backend_table(rows, backends):
        typer.echo(line)
