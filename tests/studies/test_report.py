"""HTML reports: the page, its figures, the index, the runner's call, and a real browser.

One smoke run of the toy study (and one with failing trials) per module; the runner writes their
reports itself, so every test here also checks the automatic call at the end of a sitting.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from studies.cli import main
from studies.config import resolve_config
from studies.registry import get_study
from studies.reports import write_index, write_report
from studies.reports.model import format_value
from studies.reports.stats import bootstrap_mean_ci
from studies.runner import EXIT_FAILED, run_study
from studies.uncertainty_reward.config import DOMAIN_SECTIONS

TOY = get_study("toy")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def toy_config(**sets):
    return resolve_config(TOY.config_class, profile=TOY.profiles["smoke"], sets=list(sets.items()))


def run_toy(out: Path, **sets):
    return run_study(
        TOY, toy_config(**sets), profile="smoke", out=out, use_cache=False, progress=False
    )


@pytest.fixture(scope="module")
def runs_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("runs")


@pytest.fixture(scope="module")
def smoke_run(runs_dir) -> Path:
    out = runs_dir / "smoke"
    summary = run_toy(out)
    assert summary.complete and summary.report == out / "report" / "index.html"
    return out


@pytest.fixture(scope="module")
def failed_run(runs_dir) -> Path:
    out = runs_dir / "failed"
    summary = run_toy(out, fail_seeds=[1])
    assert summary.exit_code == EXIT_FAILED and summary.report is not None
    return out


UNCERTAINTY_REWARD = get_study("uncertainty_reward")


@pytest.fixture(scope="module")
def ur_run(tmp_path_factory) -> Path:
    """One smoke run of the uncertainty-versus-reward study; the runner writes its report."""
    root = tmp_path_factory.mktemp("uncertainty_reward")
    config = resolve_config(
        UNCERTAINTY_REWARD.config_class, profile=UNCERTAINTY_REWARD.profiles["smoke"]
    )
    summary = run_study(
        UNCERTAINTY_REWARD,
        config,
        profile="smoke",
        out=root / "run",
        cache_dir=root / "cache",
        progress=False,
    )
    assert summary.complete and not summary.failed, summary.line()
    assert summary.report == root / "run" / "report" / "index.html"
    return root / "run"


SCALING = get_study("scaling")


@pytest.fixture(scope="module")
def scaling_run(tmp_path_factory) -> Path:
    """One smoke run of the scaling study; the runner writes its report."""
    root = tmp_path_factory.mktemp("scaling")
    config = resolve_config(SCALING.config_class, profile=SCALING.profiles["smoke"])
    summary = run_study(
        SCALING, config, profile="smoke", out=root / "run", cache_dir=root / "cache", progress=False
    )
    assert summary.complete and not summary.failed, summary.line()
    return root / "run"


class _Links(HTMLParser):
    """Every tag with its attributes, and the page's text."""

    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, {k: v or "" for k, v in attrs}))

    def handle_data(self, data):
        self.text.append(data)


def parse(page: Path) -> _Links:
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser


def page_text(page: Path) -> str:
    return " ".join(" ".join(parse(page).text).split())


def embedded_pngs(page: Path) -> list[bytes]:
    images = [attrs["src"] for tag, attrs in parse(page).tags if tag == "img"]
    assert all(src.startswith("data:image/png;base64,") for src in images), images
    return [base64.b64decode(src.split(",", 1)[1]) for src in images]


def test_the_runner_writes_the_page_and_every_figure_as_png_and_svg(smoke_run):
    page = smoke_run / "report" / "index.html"
    assert page.is_file()
    pngs = sorted((smoke_run / "report" / "figures").glob("*.png"))
    svgs = sorted((smoke_run / "report" / "figures").glob("*.svg"))
    assert pngs and [p.stem for p in pngs] == [s.stem for s in svgs]
    for svg in svgs:
        assert ET.parse(svg).getroot().tag == "{http://www.w3.org/2000/svg}svg"
    # The page embeds exactly the figures saved beside it.
    embedded = embedded_pngs(page)
    assert sorted(embedded) == sorted(p.read_bytes() for p in pngs)
    assert all(data.startswith(PNG_MAGIC) for data in embedded)


def _external(value: str) -> bool:
    return value.strip().lower().startswith(("http://", "https://", "//", "ftp://"))


@pytest.mark.parametrize("which", ["smoke_run", "failed_run", "ur_run", "scaling_run"])
def test_the_page_is_self_contained_and_its_local_links_resolve(which, request):
    run_dir = request.getfixturevalue(which)
    page = run_dir / "report" / "index.html"
    parsed = parse(page)
    links = []
    for tag, attrs in parsed.tags:
        assert tag != "script" or "src" not in attrs, attrs
        for name in ("src", "href", "srcset", "data", "poster", "action"):
            if name in attrs:
                assert not _external(attrs[name]), (tag, attrs)
                links.append(attrs[name])
    assert "url(http" not in page.read_text(encoding="utf-8")  # nothing fetched from CSS either
    local = [v for v in links if not v.startswith(("#", "data:"))]
    assert local, "the page links its CSVs and figure files"
    for target in local:
        assert (page.parent / target).is_file(), target
    anchors = {attrs["id"] for _, attrs in parsed.tags if "id" in attrs}
    for target in (v for v in links if v.startswith("#")):
        assert target[1:] in anchors, target


def test_the_page_shows_the_study_section_every_table_and_the_manifest(smoke_run):
    text = page_text(smoke_run / "report" / "index.html")
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    assert "Ball volumes by dimension" in text and "complete" in text
    # Headline statistics with their intervals.
    assert "mean |error|, adaptive Monte Carlo" in text and "95% percentile bootstrap" in text
    assert "Halton minus adaptive |error|" in text
    for name, rows in manifest["table_rows"].items():
        assert f"{name} ({rows} rows)" in text
    assert "abs_error (volume)" in text  # column headers carry the schema's units
    for field, doc in (("tolerance", "Target standard error"), ("num_seeds", "Seeds per dim")):
        assert field in text and doc in text
    assert manifest["git"]["commit"][:10] in text
    assert manifest["machine"]["cpu_model"] in text
    assert "8 of 8 done, 0 failed" in text
    assert "estimate" in text and "matched" in text  # per-stage trial times
    assert "package versions" in text and manifest["packages"]["numpy"] in text


def test_a_run_with_failed_trials_renders_with_its_failures(failed_run):
    page = failed_run / "report" / "index.html"
    text = page_text(page)
    manifest = json.loads((failed_run / "manifest.json").read_text())
    assert len(manifest["failed_trials"]) == 2
    assert "2 failed" in text and "Failures" in text
    for tid, error in manifest["failed_trials"].items():
        assert tid in text and error in text
    assert "Traceback" in text  # the log's tail
    logs = [
        a["href"] for t, a in parse(page).tags if t == "a" and a.get("href", "").endswith(".log")
    ]
    assert len(logs) == 2
    assert "summary table is computed once every trial has finished" in text
    assert "No Halton estimates yet" in text
    assert embedded_pngs(page)  # the finished trials are still drawn


def test_the_index_lists_every_run_with_its_headline_and_report(smoke_run, failed_run, runs_dir):
    broken = runs_dir / "broken"
    broken.mkdir(exist_ok=True)
    (broken / "run.json").write_text(json.dumps({"format_version": 1, "study": "toy"}))
    out = runs_dir.parent / "index-test" / "index.html"
    assert write_index(runs_dir, out) == out
    parsed = parse(out)
    text = page_text(out)
    reports = [a["href"] for t, a in parsed.tags if t == "a"]
    for run_dir in (smoke_run, failed_run):
        link = os.path.relpath(run_dir / "report" / "index.html", out.parent)
        assert link in reports
        assert (out.parent / link).is_file()
    manifest = json.loads((smoke_run / "manifest.json").read_text())
    assert manifest["git"]["commit"][:10] in text and "smoke" in text
    assert f"{manifest['machine']['cpu_model']}, {manifest['machine']['cpus_usable']} of" in text
    assert "mean |error|, adaptive Monte Carlo" in text and "2 failed" in text
    assert "unreadable" in text and "manifest.json is missing" in text
    shutil.rmtree(broken)


def test_a_run_under_reports_runs_rewrites_the_index(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    code = main(["run", "toy", "--profile", "smoke", "--no-cache", "--no-progress"])
    assert code == 0
    (run_dir,) = (p for p in (tmp_path / "reports" / "runs").iterdir() if p.is_dir())
    out = capsys.readouterr().out
    assert f"report: {Path('reports', 'runs', run_dir.name, 'report', 'index.html')}" in out
    # The study's headline numbers follow the report's path, one indented line each.
    assert "\n  mean |error|, adaptive Monte Carlo: " in out
    index = tmp_path / "reports" / "index.html"
    assert f"runs/{run_dir.name}/report/index.html" in [
        a["href"] for t, a in parse(index).tags if t == "a"
    ]
    # python -m studies index rebuilds it from the runs directory.
    index.unlink()
    assert main(["index"]) == 0 and index.is_file()


def test_no_report_skips_it_and_the_report_command_writes_it_later(tmp_path, capsys):
    out = tmp_path / "quiet"
    argv = ["run", "toy", "--profile", "smoke", "--no-cache", "--no-progress", "--out", str(out)]
    assert main([*argv, "--no-report"]) == 0
    assert (out / "manifest.json").is_file() and not (out / "report").exists()
    assert "report:" not in capsys.readouterr().out
    assert main(["report", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out / "report" / "index.html")
    assert embedded_pngs(out / "report" / "index.html")
    assert main(["report", "--text", str(out)]) == 0
    text = capsys.readouterr().out
    assert text.startswith("toy (smoke), complete: 8/8 trials") and "summary: 4 rows" in text


def test_a_report_error_is_one_line_and_the_run_is_kept(tmp_path, capsys):
    out = tmp_path / "blocked"
    run_toy(out)
    shutil.rmtree(out / "report")
    (out / "report").write_text("a file where the report directory goes")
    capsys.readouterr()
    summary = run_toy(out)  # a second sitting: nothing to run, then the report fails
    assert summary.exit_code == 0 and summary.report is None
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("report not written (") and str(out) in err[0]
    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["sittings"]) == 2 and manifest["complete"]


def test_a_rewritten_report_drops_figures_it_no_longer_draws(smoke_run):
    figures = smoke_run / "report" / "figures"
    stale = figures / "old-section-old-figure.png"
    stale.write_bytes(PNG_MAGIC)
    keep = figures / "notes.txt"
    keep.write_text("not a figure")
    write_report(smoke_run)
    assert not stale.exists() and keep.exists()
    assert list(figures.glob("*.png"))
    keep.unlink()


def test_report_refuses_what_is_not_a_run_with_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no run.json" in err[0]
    assert not (tmp_path / "report").exists()
    assert main(["index", "--runs-dir", str(tmp_path / "absent")]) == 2


def test_bootstrap_interval_is_seeded_and_covers_the_mean():
    values = np.random.default_rng(0).normal(1.0, 0.5, size=200)
    mean, low, high = bootstrap_mean_ci(values)
    assert low < mean < high and low < 1.0 < high
    assert high - low == pytest.approx(2 * 1.96 * 0.5 / np.sqrt(200), rel=0.25)
    assert bootstrap_mean_ci(values) == (mean, low, high)
    assert bootstrap_mean_ci([3.0]) == (3.0, None, None)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean_ci([1.0, float("nan")])


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (1792, "1,792"),
        (np.int64(4096), "4,096"),
        (0.0123456, "0.01235"),
        (np.float64(3.14159), "3.142"),
        (0.000123, "1.230e-04"),
        (123456.0, "1.235e+05"),
        (float("nan"), "–"),
        (None, "–"),
        (True, "yes"),
        ("adaptive", "adaptive"),
    ],
)
def test_format_value(value, text):
    assert format_value(value) == text


# -- a real browser --------------------------------------------------------------------------------

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--window-size=1280,1600",
)


def _browser_paths() -> tuple[str | None, str | None, str | None]:
    """``(chromium, chromedriver, why not)``: Debian's ``chromium`` and ``chromium-driver``."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        return None, None, "selenium is not installed (pip install -c constraints.txt -e '.[test]')"
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if chromium is None or driver is None:
        return (
            None,
            None,
            (
                "Chromium or its driver is not installed (on Debian: apt-get install chromium "
                "chromium-driver)"
            ),
        )
    return chromium, driver, None


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    chromium, driver_path, why = _browser_paths()
    if why is not None:
        if os.environ.get("CI"):
            pytest.fail(f"the browser test must run in CI (CI is set): {why}")
        pytest.skip(f"no browser test: {why}")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=driver_path), options=options)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def _screenshot_colours(png: bytes) -> tuple[int, float]:
    """Distinct colours of a screenshot and the share of pixels unlike its commonest colour."""
    from PIL import Image

    pixels = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).reshape(-1, 3).astype(np.uint32)
    # One integer per colour: a 1-D unique is a hundred times faster than np.unique(axis=0).
    packed = pixels[:, 0] << 16 | pixels[:, 1] << 8 | pixels[:, 2]
    _, counts = np.unique(packed, return_counts=True)
    return len(counts), 1.0 - counts.max() / counts.sum()


@pytest.mark.parametrize("which", ["smoke_run", "failed_run", "ur_run", "scaling_run", "index"])
def test_the_page_opens_in_headless_chromium(which, browser, request, smoke_run, failed_run):
    if which == "index":
        page = write_index(smoke_run.parent, smoke_run.parent.parent / "browser" / "index.html")
        expected_images = 0
    else:
        page = request.getfixturevalue(which) / "report" / "index.html"
        expected_images = len(embedded_pngs(page))
        assert expected_images >= 1
    browser.get_log("browser")  # drop what an earlier page logged
    browser.get(page.resolve().as_uri())
    from selenium.webdriver.support.ui import WebDriverWait

    # A page of many embedded figures can still be parsing when get() returns on a loaded
    # machine (seen with the uncertainty_reward report): wait for it rather than fail.
    WebDriverWait(browser, 60).until(
        lambda b: b.execute_script("return document.readyState") == "complete"
    )
    assert browser.title
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "WARNING")]
    assert not errors, errors
    images = browser.execute_script(
        "return Array.from(document.images).map(i => [i.complete, i.naturalWidth, i.naturalHeight])"
    )
    assert len(images) == expected_images
    assert all(done and width > 0 and height > 0 for done, width, height in images), images
    colours, share = _screenshot_colours(browser.get_screenshot_as_png())
    assert colours > 200 and share > 0.05, (colours, share)


# -- the uncertainty-versus-reward study's sections ----------------------------------------------


def test_the_uncertainty_reward_report_has_its_sections_and_figures(ur_run):
    text = page_text(ur_run / "report" / "index.html")
    assert "Uncertainty against reward" in text and "Calibration" in text
    # What was asked and how, from the manifest's config.
    for words in ("SlidingBlock: families bbb, exact_gp, deep_ensemble", "failure: no_swing_up"):
        assert words in text
    figures = ur_run / "report" / "figures"
    for stem in (
        "uncertainty-against-reward-sigma-vs-reward-slidingblock",
        "uncertainty-against-reward-sigma-vs-reward-furuta",
        "uncertainty-against-reward-roc-slidingblock",
        "calibration-reliability",
        "calibration-pit",
        "calibration-nll-crps",
        "calibration-sharpness-vs-error",
        "pictures-of-behaviour-filmstrip-slidingblock",
        "pictures-of-behaviour-filmstrip-furuta",
    ):
        assert (figures / f"{stem}.png").read_bytes().startswith(PNG_MAGIC), stem
        assert ET.parse(figures / f"{stem}.svg").getroot().tag.endswith("svg"), stem


def test_a_damaged_filmstrip_is_a_note_and_the_rest_still_renders(ur_run, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(ur_run, copy, ignore=shutil.ignore_patterns("report"))
    damaged = sorted(copy.glob("trials/trial/*SlidingBlock*/artifacts/filmstrip.npz"))
    assert damaged
    for path in damaged:
        path.write_bytes(b"not a zip")
    page = write_report(copy)
    text = page_text(page)
    assert "unreadable filmstrip.npz" in text
    figures = copy / "report" / "figures"
    assert (figures / "pictures-of-behaviour-filmstrip-furuta.png").is_file()
    assert not (figures / "pictures-of-behaviour-filmstrip-slidingblock.png").exists()


def test_the_uncertainty_reward_headline_equals_the_tables(ur_run):
    from studies.reports.sections import study_headline
    from studies.store import load_run

    run = load_run(ur_run)
    statistics = study_headline(run)
    assert len(statistics) == 3
    correlation, detection = run.tables["correlation"], run.tables["detection"]
    cell = (
        (correlation["domain"] == "SlidingBlock")
        & (correlation["family"] == "bbb")
        & (correlation["setting"] == "single")
    )
    for statistic, target in zip(statistics[:2], ("reward", "regret_reward"), strict=True):
        row = correlation[cell & (correlation["target"] == target)].iloc[0]
        assert (statistic.value, statistic.low, statistic.high) == (
            row["spearman"],
            row["spearman_low"],
            row["spearman_high"],
        )
    rows = detection[
        (detection["domain"] == "SlidingBlock")
        & (detection["family"] == "bbb")
        & (detection["setting"] == "single")
        & (detection["failure_rule"] == run.manifest["config"]["sliding_block"]["failure"])
    ]
    sigma = rows[rows["score"] == "sigma_d"].iloc[0]
    distance = rows[rows["score"] == "distance"].iloc[0]
    assert (statistics[2].value, statistics[2].low, statistics[2].high) == (
        sigma["roc_auc"],
        sigma["roc_auc_low"],
        sigma["roc_auc_high"],
    )
    assert f"distance from training: {distance['roc_auc']:.2f} [" in statistics[2].label
    # The page shows the same numbers, and the index page lists them.
    text = page_text(ur_run / "report" / "index.html")
    for statistic in statistics:
        assert statistic.label in text
        assert f"{format_value(statistic.value)} [{format_value(statistic.low)}," in text


def test_the_uncertainty_reward_prose_counts_the_cells_from_the_tables(ur_run):
    from studies.store import load_run

    run = load_run(ur_run)
    reward = run.tables["correlation"]
    reward = reward[reward["target"] == "reward"].dropna(subset=["spearman_low"])
    below = int((reward["spearman_high"] < 0).sum())
    text = page_text(ur_run / "report" / "index.html")
    assert f"lies below 0 in {below} of {len(reward)} domain x family x setting cells" in text
    detection = run.tables["detection"]
    rules = {d: run.manifest["config"][s]["failure"] for d, s in DOMAIN_SECTIONS.items()}
    detection = detection[detection["failure_rule"] == detection["domain"].map(rules)]
    wide = detection.pivot_table(
        index=["domain", "family", "setting"], columns="score", values="roc_auc"
    ).dropna(subset=["sigma_d", "distance"])
    better = int((wide["distance"] > wide["sigma_d"]).sum())
    assert f"better than sigma_d (a higher ROC-AUC) in {better} of {len(wide)} cells" in text


def test_the_uncertainty_reward_claims_quote_the_tables_and_judge_by_the_intervals(ur_run):
    from studies.reports.claims import VERDICTS, claims_markdown, study_claims
    from studies.store import load_run

    run = load_run(ur_run)
    pendulum, own_failure = study_claims(run)
    assert pendulum.verdict in VERDICTS and own_failure.verdict in VERDICTS
    correlation = run.tables["correlation"]
    rows = correlation[
        (correlation["domain"] == "Furuta")
        & (correlation["family"] == "bbb")
        & (correlation["target"] == "reward")
    ]
    assert len(rows) == 2
    for _, row in rows.iterrows():
        # The measured text quotes each cell's interval as the table holds it.
        quoted = f"{row['spearman']:.2f} [{row['spearman_low']:.2f}, {row['spearman_high']:.2f}]"
        assert quoted in pendulum.measured
    below = (rows["spearman_high"] < 0).sum()
    expected = "holds" if below == 2 else "partly holds" if below else "does not hold"
    assert pendulum.verdict == expected
    assert bool(pendulum.why) == (expected != "holds")
    text = claims_markdown([run], base=ur_run.parent)
    assert f"**{pendulum.verdict}**" in text and pendulum.measured in text
