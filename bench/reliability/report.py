"""reports/reliability.md from the harness's result."""

from __future__ import annotations

from typing import Any


def _yes(ok: bool | None) -> str:
    return "yes" if ok else ("—" if ok is None else "**NO**")


def _reason(text: str) -> str:
    """The refusal without the run's scratch path (which only names the directory)."""
    head, _, rest = text.partition(": /")
    tail = rest.split(": ", 1)[1] if ": " in rest else rest
    return f"{head}: …: {tail}"[:110].replace("|", "/")


def _lag(run: dict[str, Any]) -> str:
    lag = run.get("event_loop_lag") or {}
    if not lag.get("ticks"):
        return "—"
    return " / ".join(
        f"{100 * lag[k]:.1f} %" for k in ("late_over_10ms", "late_over_50ms", "late_over_250ms")
    )


def _allows(d: dict[str, Any]) -> str:
    if "bucket_allows" not in d:
        return ""
    return f" (the requests took {d['seconds']} s: the bucket allows {d['bucket_allows']})"


def _shared_limit(x: dict[str, Any] | None) -> list[str]:
    if not x:
        return []
    db, mem = x.get("database", {}), x.get("memory://", {})

    def cost(d: dict[str, Any]) -> str:
        c = d.get("one_client_ms") or {}
        return f"{c.get('p50', '—')} / {c.get('p99', '—')} ms"

    return [
        f"- Rate limit {x['limit']} per key across {x['setup']}, {x['requests']} requests "
        f"alternating between the instances on new connections: storage `database` answered "
        f"**{db.get('answered')}**, refused {db.get('refused_429')} with 429 (problem+json "
        f"{_yes(db.get('problem_json'))}, Retry-After {db.get('retry_after')} s); `memory://` "
        f"(per process) answered {mem.get('answered')} (4 processes: up to 80). The bucket "
        f"refills one token every 3 s, so requests that take longer than an instant get a few "
        f"more than 20{_allows(db)}. One client, GET /v1/models p50 / p99: "
        f"{cost(db)} with `database`, {cost(mem)} with `memory://`.",
    ]


def markdown(r: dict[str, Any]) -> str:
    lines = [
        "# Reliability and security",
        "",
        f"`{r['command']}` · started {r['started']} · {r.get('seconds', '?')} s · "
        f"{'quick (smoke) run' if r.get('quick') else 'full run'}",
        "",
        f"Code: commit `{r.get('commit')}`{' (uncommitted changes)' if r.get('dirty') else ''}.",
        *([r["dirty_note"], ""] if r.get("dirty_note") else []),
        "",
        f"Machine: {r['machine']}",
        "",
        "Every figure below was measured by this run, on servers started in child processes as",
        "a user starts them (uvicorn), on this machine (2 cores; the load section gives the load",
        "average before and after each run: anything else running shows there).",
        "",
    ]
    broken = [k for k, v in r.items() if isinstance(v, dict) and "error" in v]
    for k in broken:
        lines += [f"**Section {k} failed:** {r[k]['error']}", ""]
    if "fuzz" in r and "error" not in r["fuzz"]:
        f = r["fuzz"]
        lines += [
            "## Fuzzing (schemathesis, the service's own OpenAPI document)",
            "",
            "| operations | examples per operation and mode | seed | calls | 2xx | 4xx "
            "| 5xx (client) | 5xx (server metrics) | other failures | stored = acknowledged |",
            "|---|---|---|---|---|---|---|---|---|---|",
            f"| {f['operations']} | {f['examples_per_operation_and_mode']} (valid and invalid) "
            f"| {f['seed']} | {f['calls']} | {f['by_class'].get('2xx', 0)} "
            f"| {f['by_class'].get('4xx', 0)} | {f['server_errors']} "
            f"| {f['server_5xx_by_metrics']} | {f['failure_count']} "
            f"| {_yes(f['stored_matches_acknowledged'])} |",
            "",
            "Other failures: a rejection that is not `application/problem+json`, or an accepted",
            "prediction/rollout outside the simulator's limits (−9…5 m/s², IDM bounds).",
            "",
        ]
    if "security" in r and "error" not in r["security"]:
        s = r["security"]
        m = s["matrix"]
        rl = s["rate_limit"]
        su = s["startup_error"]
        lines += [
            "## Security",
            "",
            f"- Matrix: {m['operations']} operations × (no key, a wrong key, fleet B's key; admin "
            f"routes with a fleet key): {m['refused']} of {m['calls']} calls refused; "
            f"fleet A's driver intact afterwards: {_yes(m['fleet_a_intact'])}.",
            f"- Rotation (two keys of fleet A at once): old key {s['rotation']['old_key']}, "
            f"new key {s['rotation']['new_key']}.",
            f"- Rate limit {rl['limit']} per key: {rl['ok_before_429']} answered before the "
            f"first 429; then {rl['status']} problem+json {_yes(rl['problem_json'])}, "
            f"Retry-After {rl['retry_after']} s; another key meanwhile {rl['other_key_status']}.",
            *_shared_limit(s.get("shared_rate_limit")),
            f"- Start-up with a bad key list: exit {su['exit_code']}, names the variable "
            f"{_yes(su['names_the_variable'])}, key printed: "
            f"{'**yes**' if su['key_printed'] else 'no'}.",
            "",
        ]
    if "logs" in r:
        lg = r["logs"]
        lines += [
            f"Logs of every server of this run: {lg['files']} files, {lg['lines']} lines; "
            f"lines with a key: **{lg['lines_with_a_key']}**, with an upload's payload: "
            f"**{lg['lines_with_payload']}**.",
            "",
        ]
    if "artifacts" in r and "error" not in r["artifacts"]:
        a = r["artifacts"]
        lines += [
            "## Artifact faults",
            "",
            "| fault | start-up: /readyz, predict | reason | activation | registration "
            "| old model serves on |",
            "|---|---|---|---|---|---|",
        ]
        for fault, st in a["startup"].items():
            act = a["activation"].get(fault, {})
            lines.append(
                f"| {fault} | {st['readyz']}, {st['predict']} | {_reason(st['reason'])} "
                f"| {act.get('activate', '—')} | {act.get('register', '—')} "
                f"| {_yes(act.get('still_serving'))} |"
            )
        lines += ["", f"Every fault refused: {_yes(a['all_refused'])}.", ""]
    if "crash" in r and "error" not in r["crash"]:
        lines += [
            "## Crash safety (SIGKILL of the server's process group, restart, check)",
            "",
            "| case | kills | acknowledged writes lost | integrity + FK + no half-written row "
            "+ no job left running | median restart |",
            "|---|---|---|---|---|",
        ]
        for c in r["crash"].values():
            if "skipped" in c:
                lines.append(f"| {c['skipped']} | — | — | — | — |")
                continue
            lines.append(
                f"| {c['case']} | {c['kills']} | **{c['lost']}** | {_yes(c['all_checks_ok'])} "
                f"| {c['restart_s_median']:.1f} s |"
            )
        up = r["crash"].get("uploads", {})
        ad = r["crash"].get("adaptations", {})
        pup = r["crash"].get("uploads (postgresql)", {})
        pad = r["crash"].get("adaptations (postgresql)", {})
        lines += [
            "",
            f"Uploads: {up.get('acked', '?')} acknowledged events over all kills on SQLite, "
            f"{pup.get('acked', '—')} on PostgreSQL. Adaptations: jobs marked interrupted at "
            f"restart {ad.get('jobs_marked_interrupted', '?')} (SQLite), "
            f"{pad.get('jobs_marked_interrupted', '—')} (PostgreSQL); "
            f"'lost' there counts drivers no longer served the delta they had. Artifact switch: "
            f"'lost' counts restarts where the served model was not the database's single "
            f"active one, or neither the last acknowledged switch nor the one in flight. "
            f"Retraining: the job must be marked interrupted (or have finished), nothing "
            f"half-trained registered. On PostgreSQL the checks are consistency queries (rows "
            f"whose parent is gone, rows that do not decode, one active artifact, no job left "
            f"running); the database server itself is not killed, the service's processes are.",
            "",
        ]
    if "consistency" in r and "error" not in r["consistency"]:
        lines += [
            "## Cross-worker consistency",
            "",
            "Cycles of adapt (activated), delete, re-create, each followed by a prediction on a",
            "new connection to every instance (any worker may take it).",
            "",
            "| setup, mode | checks | stale answers | predict p50 / p99 (one client, with delta) |",
            "|---|---|---|---|",
        ]
        for name, c in r["consistency"].items():
            cost = c["cost"]
            lines.append(
                f"| {name} | {c['checks']} | **{c['stale']}** "
                f"| {cost['p50_ms']:.2f} / {cost['p99_ms']:.2f} ms |"
            )
        lines += [
            "",
            "Artifact switches through one instance (round robin), then two predictions on a new",
            "connection to every instance: answered by the model just activated?",
            "",
            "| setup, mode | switches | checks | answers from the previous model |",
            "|---|---|---|---|",
        ]
        for name, c in r["consistency"].items():
            sw = c.get("switches")
            if sw:
                lines.append(f"| {name} | {sw['switches']} | {sw['checks']} | **{sw['stale']}** |")
        costs = [
            (name, c["lookup_cost"])
            for name, c in r["consistency"].items()
            if "p50_us" in str(c.get("lookup_cost"))
        ]
        sqlite_cost = (r.get("load") or {}).get("sqlite_1_worker", {}).get("lookup_cost")
        if isinstance(sqlite_cost, dict) and "version_and_delta_id" in sqlite_cost:
            costs.append(("sqlite (the load run's database)", sqlite_cost))
        if costs:
            lines += [
                "",
                "What the per-request read costs in-process (p50 / p99 µs; "
                f"{costs[0][1]['n']} calls each):",
                "",
                "| database | model version + driver's delta id (one statement, what every "
                "prediction runs) | version only | former: delta id only, ORM-built |",
                "|---|---|---|---|",
            ]
            for name, lc in costs:
                cells = [
                    f"{lc[k]['p50_us']} / {lc[k]['p99_us']}"
                    for k in ("version_and_delta_id", "version_only", "former_delta_id_only")
                ]
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
        lines += [
            "",
            "`strict` (the default) reads the driver's active delta id on every request; `ttl` is",
            "the former behaviour (cache trusted for 30 s), shown for comparison.",
            "",
        ]
    if "load" in r and "error" not in r["load"]:
        lines += ["## Load", ""]
        for setup, runs in r["load"].items():
            if isinstance(runs, str):
                lines += [f"- {setup}: {runs}", ""]
                continue
            if "by_operation" in runs:
                runs = {"mixed": runs}
            lines += [
                f"### {setup.replace('_', ' ')}",
                "",
                "| run | clients | s | req/s | operation | n | p50 ms | p99 ms | 5xx | "
                "transport errors | acked uploads lost | loop ticks late > 10 / 50 / 250 ms |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for name, run in runs.items():
                if not isinstance(run, dict) or "by_operation" not in run:
                    continue
                for op, st in run["by_operation"].items():
                    lines.append(
                        f"| {name} | {run['clients']} | {run['seconds']} | {run['requests_per_s']} "
                        f"| {op} | {st['n']} | {st.get('p50_ms', '—')} | {st.get('p99_ms', '—')} "
                        f"| {run['server_errors']} | {run['transport_errors']} "
                        f"| {run['acked_uploads_lost']} of {run['acked_uploads']} | {_lag(run)} |"
                    )
            where = [
                (name, run)
                for name, run in runs.items()
                if isinstance(run, dict) and "server_side" in run
            ]
            if where:
                lines += [
                    "",
                    "Where a prediction's time goes: the clients' p99 against the share the "
                    "server answered within 25 / 50 ms by its own clock (from the request's "
                    "arrival in the app), the load generator's own event loop (a 100 ms timer "
                    "late by > 50 ms; worst), a bystander process that only sleeps 10 ms at a "
                    "time (how late it wakes: the machine itself), and the CPU seconds used by "
                    "the serving process(es) and by the load generator during the run.",
                    "",
                    "| run | machine load before → after | predict p99 (clients) | server "
                    "within 25 / 50 ms | load generator late > 50 ms, worst | bystander's "
                    "10 ms sleeps: p99 late, worst | CPU s: server, load generator |",
                    "|---|---|---|---|---|---|---|",
                ]
                for name, run in where:
                    ss = run["server_side"].get("predict", {})
                    cl = run.get("client_loop_lag", {})
                    cpu = run.get("cpu", {})
                    by = run.get("bystander_wakeups", {})
                    within = " / ".join(
                        f"{100 * ss[k]:.1f} %" if k in ss else "—"
                        for k in ("within_25ms", "within_50ms")
                    )
                    la = run.get("load_average") or ["?", "?"]
                    lines.append(
                        f"| {name} | {la[0]} → {la[1]} "
                        f"| {run['by_operation']['predict'].get('p99_ms', '—')} ms "
                        f"| {within} | {100 * cl.get('late_over_50ms', 0):.1f} %, "
                        f"{cl.get('max_ms', '—')} ms "
                        f"| {by.get('p99_ms', '—')} ms, {by.get('max_ms', '—')} ms "
                        f"| {cpu.get('server_processes_s', '—')}, "
                        f"{cpu.get('load_generator_s', '—')} |"
                    )
            if "database_locked_lines" in runs:
                lines.append("")
                lines.append(f"'database is locked' in the log: {runs['database_locked_lines']}.")
            lines.append("")
    if "bodies" in r and "error" not in r["bodies"]:
        b = r["bodies"]
        lines += [
            "## Large bodies",
            "",
            "| setup | body MB | status | answered in | /healthz worst meanwhile "
            "| RSS before → peak |",
            "|---|---|---|---|---|---|",
        ]
        for name in ("cap_raised_to_64MiB", "default_cap_15MB"):
            x = b.get(name)
            if x:
                lines.append(
                    f"| {name.replace('_', ' ')} | {x['body_mb']} | {x['status']} "
                    f"| {x['answer_s']} s | {x['healthz_max_ms']} ms "
                    f"| {x['rss_before_mb']} → {x['rss_peak_mb']} MiB |"
                )
        o = b.get("default_cap_oversized")
        if o:
            lines += [
                "",
                f"Over the default cap ({o['limit_bytes']} bytes): by Content-Length "
                f"{o['content_length_status']}, chunked {o['chunked_status']} (problem+json "
                f"{_yes(o['chunked_problem_json'])}) in {o['chunked_answer_s']} s.",
            ]
        lines.append("")
    lines += [f"Section times (s): {r.get('section_seconds')}", ""]
    return "\n".join(lines)
