"""The summary table of ``python -m benchmarks``: one row per figure, from the sections' results.

Every row says what was measured, what it was compared with side by side in the same run, the
ratio and how to read it, and the target where one is stated. The rows are rebuilt from the raw
results, so a saved summary prints again with this version's table (``--from-json``); the
collectors accept the shapes of older results where a key was added later.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["SummaryRow", "collect_rows", "format_summary_table"]


@dataclass(frozen=True)
class SummaryRow:
    """One figure of the summary table."""

    section: str
    figure: str
    """What was measured."""
    value: float
    unit: str
    compared_with: str = ""
    """What it was compared with, side by side in the same run (empty: no comparison)."""
    ratio: float | None = None
    ratio_meaning: str = ""
    """How to read the ratio, e.g. ``"x faster"`` or ``"x the time"``."""
    target: str = ""
    """The issue's target, if it states one."""
    meets_target: bool | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def _ms(seconds: float) -> float:
    return 1e3 * seconds


def _rounds_extra(row: dict[str, Any], key: str) -> dict[str, Any]:
    """The per-round view of a rotating-rounds ratio (absent from results of older versions)."""
    ratio = row.get("ratios", {}).get(key)
    if ratio is None:
        return {}
    return {
        "rounds": row["timing"]["rounds"],
        "ratio_median_of_rounds": ratio["median_of_rounds"],
        "ratio_min_of_rounds": ratio["min_of_rounds"],
        "ratio_max_of_rounds": ratio["max_of_rounds"],
    }


def collect_predictive_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["predictive"]:
        s = row["seconds"]
        arch = f"{row['family']} {'-'.join(map(str, row['hidden_sizes']))}, S={row['num_samples']}"
        if row["family"] == "bbb":
            fast = s["controller"]
            label = f"BBB fast path, 1 obs ({arch})"
            for key, name, ratio_key in (
                (
                    "pyro_predictive_parallel",
                    "Predictive(parallel=True)",
                    "speedup_vs_predictive_parallel",
                ),
                (
                    "pyro_predictive_serial",
                    "Predictive(parallel=False)",
                    "speedup_vs_predictive_serial",
                ),
            ):
                parallel = key.endswith("parallel")
                ratio = s[key] / fast
                rows.append(
                    SummaryRow(
                        "predictive",
                        label,
                        _ms(fast),
                        "ms",
                        f"{name} {_ms(s[key]):.2f} ms",
                        ratio,
                        "x faster",
                        ">= 50x faster" if parallel else "",
                        (ratio >= 50) if parallel else None,
                        extra=_rounds_extra(row, ratio_key),
                    )
                )
            ratio = fast / s["bare_baddbmm"]
            rows.append(
                SummaryRow(
                    "predictive",
                    label,
                    _ms(fast),
                    "ms",
                    f"bare batched matmul {_ms(s['bare_baddbmm']):.3f} ms",
                    ratio,
                    "x the time",
                    "within 3x",
                    ratio <= 3,
                    extra=_rounds_extra(row, "controller_over_bare"),
                )
            )
            if "controller_network_only" in s:  # summaries from before it was measured lack it
                network = s["controller_network_only"]
                rows.append(
                    SummaryRow(
                        "predictive",
                        f"BBB fast path, network only, 1 obs ({arch})",
                        _ms(network),
                        "ms",
                        f"bare batched matmul {_ms(s['bare_baddbmm']):.3f} ms",
                        s["bare_baddbmm"] / network,
                        "x faster",
                        extra=_rounds_extra(row, "bare_over_controller_network"),
                    )
                )
            rows.append(
                SummaryRow(
                    "predictive",
                    f"BBB fast path, 16 obs ({arch})",
                    _ms(s["controller_batch16"]),
                    "ms",
                    f"16 calls of 1 obs {16 * _ms(fast):.2f} ms",
                    16 * fast / s["controller_batch16"],
                    "x faster",
                )
            )
            rows.append(
                SummaryRow(
                    "predictive",
                    f"BBB policy.predict, fresh draws, 1 obs ({arch})",
                    _ms(s["predict_fresh_draws"]),
                    "ms",
                    f"fast path {_ms(fast):.3f} ms",
                    s["predict_fresh_draws"] / fast,
                    "x the time",
                    extra=_rounds_extra(row, "predict_fresh_draws_over_controller"),
                )
            )
        elif row["family"] == "mc_dropout":
            rows.append(
                SummaryRow(
                    "predictive",
                    f"MC-dropout batched, 1 obs ({arch})",
                    _ms(s["controller"]),
                    "ms",
                    f"Python loop over masks {_ms(s['python_loop_over_masks']):.2f} ms",
                    s["python_loop_over_masks"] / s["controller"],
                    "x faster",
                    extra=_rounds_extra(row, "speedup_vs_python_loop"),
                )
            )
        elif row["family"] == "thakur2019":
            key = "pyro_predictive_one_pass_of_25_members"
            rows.append(
                SummaryRow(
                    "predictive",
                    f"thakur2019 25-member controller, 1 obs ({arch})",
                    _ms(s["controller"]),
                    "ms",
                    f"Pyro Predictive, one pass {_ms(s[key]):.2f} ms",
                    s[key] / s["controller"],
                    "x faster",
                    extra=_rounds_extra(row, "speedup_vs_pyro_one_pass"),
                )
            )
    return rows


def collect_gp_controller_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["controllers"]:
        if row["family"] == "exact_gp":
            label = f"exact GP controller, n={row['n']:,}, 1 obs"
            if row.get("predict_repeats") == 1:
                label += " (single run)"
        elif row["family"] == "sparse_gp":
            label = f"sparse GP controller, M={row['num_inducing']}, 1 obs"
        else:
            label = f"deep ensemble controller, K={row['num_members']}, 1 obs"
        rows.append(
            SummaryRow(
                "predictive",
                label,
                _ms(row["call_1_s"]),
                "ms",
                f"policy.predict {_ms(row['predict_1_s']):.2f} ms",
                row["predict_1_s"] / row["call_1_s"],
                "x faster",
                extra={
                    "call_16_ms": _ms(row["call_16_s"]),
                    "setup_s": row["setup_s"],
                    "predict_repeats": row.get("predict_repeats"),
                    **(
                        {"ratio_median_of_rounds": row["predict_over_call_1"]["median_of_rounds"]}
                        if "predict_over_call_1" in row
                        else {}
                    ),
                },
            )
        )
    return rows


def collect_rollout_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["cases"]:
        v = row["variants"]
        label = (
            f"{row['domain']} rollout, {row['num_episodes']} episodes x {row['horizon']} steps, "
            f"BBB S={row['num_samples']} ({row['input_dim']} in, {row['action_dim']} out)"
        )
        target = row["target_policy_over_physics"]
        rows.append(
            SummaryRow(
                "rollouts",
                label,
                v["bbb"]["episodes_per_s"],
                "episodes/s",
                f"random actions {v['random_actions']['episodes_per_s']:.1f} episodes/s",
                row["policy_over_physics"],
                "policy time / physics time",
                "" if target is None else f"<= {target:g}",
                row.get("meets_target"),
            )
        )
        replayed = v["bbb_actions_replayed"]
        rows.append(
            SummaryRow(
                "rollouts",
                label,
                v["bbb"]["episodes_per_s"],
                "episodes/s",
                f"BBB's actions replayed {replayed['episodes_per_s']:.1f} episodes/s",
                row["policy_over_physics_same_actions"],
                "policy time / physics time",
            )
        )
    return rows


def collect_training_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["fits"]:
        fused, pyro_path = row["fused"], row["pyro"]
        rows.append(
            SummaryRow(
                "training",
                f"SVI steps/s, {row['family']}, N={row['num_data']:,}, batch {row['batch_size']}",
                fused["steps_per_second_median"],
                "steps/s",
                f"Pyro ELBO loss {pyro_path['steps_per_second_median']:.1f} steps/s",
                # Older results lack the ratio of the medians: computed from the same medians.
                fused["steps_per_second_median"] / pyro_path["steps_per_second_median"],
                "x faster",
                extra={"ratio_median_of_rounds": row["speedup_fused_over_pyro_median"]},
            )
        )
    projected = {row["family"]: row["fused"]["projected_full_fit_s"] for row in result["fits"]}
    for row in result.get("full_fits", []):
        rows.append(
            SummaryRow(
                "training",
                f"whole {row['family']} fit on {row['num_data']:,} windows "
                f"({row['num_epochs']} epochs, {row['num_steps']:,} steps)",
                row["wall_time_s"],
                "s",
                f"projected from the short fits {projected[row['family']]:.0f} s"
                if row["family"] in projected
                else "",
                row["wall_time_s"] / projected[row["family"]]
                if row["family"] in projected
                else None,
                "x the projection",
            )
        )
    for row in result["fits"]:
        if not any(r["family"] == row["family"] for r in result.get("full_fits", [])):
            rows.append(
                SummaryRow(
                    "training",
                    f"{row['family']} default fit on {row['num_data']:,} windows "
                    f"({row['default_epochs']} epochs), projected",
                    row["fused"]["projected_full_fit_s"],
                    "s",
                )
            )
    return rows


def collect_gp_fit_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    by_n = result["exact_gp_vs_n"]
    smallest = min(
        (r for r in by_n if r["solver"] == "cholesky"), key=lambda r: r["n"], default=None
    )
    cholesky = {r["n"]: r for r in by_n if r["solver"] == "cholesky"}
    for row in by_n:
        label = (
            f"exact GP marginal-likelihood step, n={row['n']:,}, D={row['input_dim']} "
            f"({row['solver_used']}" + (", single run)" if row.get("step_repeats") == 1 else ")")
        )
        extra: dict[str, Any] = {"step_repeats": row.get("step_repeats")}
        if row["solver"] == "cg" and row["n"] in cholesky:
            base = cholesky[row["n"]]
            compared = f"Cholesky at the same n {base['step_s']:.3f} s"
            ratio, meaning = base["step_s"] / row["step_s"], "x faster"
            if "cholesky_over_cg" in row:  # alternating runs (absent from older results)
                extra["ratio_median_of_rounds"] = row["cholesky_over_cg"]["median_of_rounds"]
        elif smallest is not None and row is not smallest:
            compared = f"n={smallest['n']:,} {smallest['step_s']:.3f} s"
            ratio, meaning = row["step_s"] / smallest["step_s"], "x the time"
        else:
            compared, ratio, meaning = "", None, ""
        rows.append(
            SummaryRow("training", label, row["step_s"], "s", compared, ratio, meaning, extra=extra)
        )
    sweeps = [(row, "n sweep") for row in by_n]
    sweeps += [(row, "D sweep") for row in result["exact_gp_vs_dim"]]
    for row, sweep in sweeps:
        if "fit_s" in row:
            rows.append(
                SummaryRow(
                    "training",
                    f"exact GP whole fit (L-BFGS, <= 100 iterations), n={row['n']:,}, "
                    f"D={row['input_dim']} ({sweep})",
                    row["fit_s"],
                    "s",
                    extra={
                        "evaluations": row["fit_evaluations"],
                        "converged": row["fit_converged"],
                    },
                )
            )
    by_dim = result["exact_gp_vs_dim"]
    lowest = min(by_dim, key=lambda r: r["input_dim"], default=None)
    for row in by_dim:
        compare = lowest is not None and row is not lowest
        rows.append(
            SummaryRow(
                "training",
                f"exact GP marginal-likelihood step, n={row['n']:,}, D={row['input_dim']}",
                row["step_s"],
                "s",
                f"D={lowest['input_dim']} {lowest['step_s']:.3f} s" if compare else "",
                row["step_s"] / lowest["step_s"] if compare else None,
                "x the time" if compare else "",
            )
        )
    sparse = result["sparse_gp"]
    first = sparse[0] if sparse else None
    for row in sparse:
        compare = first is not None and row is not first
        rows.append(
            SummaryRow(
                "training",
                f"sparse GP fit, n={row['n']:,}, M={row['num_inducing']}, "
                f"{row['num_steps']} steps of {row['batch_size']}",
                row["fit_s"],
                "s",
                f"n={first['n']:,} {first['fit_s']:.1f} s" if compare else "",
                row["fit_s"] / first["fit_s"] if compare else None,
                "x the time" if compare else "",
                extra={
                    "step_s": row["step_s"],
                    "init_s": row["init_s"],
                    "heldout_rmse": row["heldout_rmse"],
                    "heldout_rmse_of_mean_predictor": row["heldout_rmse_of_mean_predictor"],
                },
            )
        )
    return rows


def collect_low_dim_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    for row in result["sliding_block_step"]:
        if row["B"] == 100:
            rows.append(
                SummaryRow(
                    "envs",
                    "sliding block batched step, B=100",
                    row["step_us"],
                    "us",
                    f"its vectorised dynamics alone {row['dynamics_only_us']:.1f} us",
                    row["step_us"] / row["dynamics_only_us"],
                    "x the time",
                )
            )
    linear = result["rollout_overhead"]["linear"]
    rows.append(
        SummaryRow(
            "envs",
            "sliding block rollout(), 100 episodes, linear policy",
            linear["rollout_ms_per_batch"],
            "ms",
            f"bare env loop {linear['bare_loop_ms_per_batch']:.2f} ms",
            linear["rollout_ms_per_batch"] / linear["bare_loop_ms_per_batch"],
            "x the time",
        )
    )
    expert = result["furuta_expert"]
    worst = min(expert["contexts"], key=lambda c: c["success_rate"])
    rows.append(
        SummaryRow(
            "envs",
            f"Furuta expert swing-up success, {expert['episodes_per_context']} episodes x "
            f"{len(expert['contexts'])} contexts (lowest context)",
            worst["success_rate"],
            "fraction",
        )
    )
    return rows


def collect_mujoco_rows(result: dict[str, Any]) -> list[SummaryRow]:
    rows = []
    by = {(r["domain"], r["variant"]): r for r in result["results"]}
    # Results of older versions hold the best of `repeats` sequential runs, not rounds.
    if "rounds" in result:
        statistic = (
            "single run" if result["rounds"] == 1 else f"median of {result['rounds']} rounds"
        )
    else:
        statistic = f"best of {result['repeats']}"
    for domain in dict.fromkeys(r["domain"] for r in result["results"]):
        single = by.get((domain, "gym.make single"))
        for (d, variant), row in by.items():
            if d != domain or not variant.startswith(("batched B=", "mujoco.rollout")):
                continue
            if variant == "batched B=1":
                continue
            per_round = row.get("rate_over_gym_single")
            extra = (
                {
                    "rounds": result["rounds"],
                    "ratio_median_of_rounds": per_round["median_of_rounds"],
                }
                if per_round is not None and single
                else {}
            )
            rows.append(
                SummaryRow(
                    "envs",
                    f"{domain} env steps/s with the expert, {variant} ({statistic})",
                    row["env_steps_per_second"],
                    "steps/s",
                    f"gym.make single {single['env_steps_per_second']:.0f} steps/s"
                    if single
                    else "",
                    row["env_steps_per_second"] / single["env_steps_per_second"]
                    if single
                    else None,
                    "x the rate" if single else "",
                    extra=extra,
                )
            )
    return rows


def collect_end_to_end_rows(result: dict[str, Any]) -> list[SummaryRow]:
    return [
        SummaryRow(
            "end to end",
            f"{job['command']} ({job['profile']}), wall time, median of {job['repeats']}",
            job["wall_s_median"],
            "s",
        )
        for job in result["jobs"]
    ]


def collect_rows(sections: dict[str, dict[str, Any]]) -> list[SummaryRow]:
    """The summary table's rows from the sections that ran (and did not fail)."""

    def ok(name: str) -> dict[str, Any] | None:
        entry = sections.get(name)
        return None if entry is None or "error" in entry else entry["result"]

    rows: list[SummaryRow] = []
    collectors = [
        ("predictive", collect_predictive_rows),
        ("gp", collect_gp_controller_rows),
        ("rollouts", collect_rollout_rows),
        ("training", collect_training_rows),
        ("gp", collect_gp_fit_rows),
        ("low_dim_envs", collect_low_dim_rows),
        ("mujoco_steps", collect_mujoco_rows),
        ("end_to_end", collect_end_to_end_rows),
    ]
    for name, collect in collectors:
        result = ok(name)
        if result is not None:
            rows += collect(result)
    return rows


def _format_value(value: float, unit: str) -> str:
    if unit == "fraction":
        return f"{value:.4f}"
    magnitude = abs(value)
    digits = 3 if magnitude < 1 else 2 if magnitude < 10 else 1 if magnitude < 1000 else 0
    return f"{value:,.{digits}f} {unit}"


def format_summary_table(rows: Sequence[SummaryRow]) -> str:
    """The table as Markdown (it reads as plain text too)."""
    lines = [
        "| figure | measured | compared with (same run) | ratio | target |",
        "|---|---:|---|---:|---|",
    ]
    section = None
    for row in rows:
        if row.section != section:
            section = row.section
            lines.append(f"| **{section}** | | | | |")
        ratio = "" if row.ratio is None else f"{row.ratio:,.2f} {row.ratio_meaning}"
        if row.ratio is not None and "ratio_median_of_rounds" in row.extra:
            ratio += f" (per-round median {row.extra['ratio_median_of_rounds']:,.2f})"
        target = row.target
        if row.meets_target is not None:
            target += " (met)" if row.meets_target else " (MISSED)"
        lines.append(
            f"| {row.figure} | {_format_value(row.value, row.unit)} | {row.compared_with} | "
            f"{ratio} | {target} |"
        )
    return "\n".join(lines)
