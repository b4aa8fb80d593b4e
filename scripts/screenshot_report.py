"""Render a run's HTML report to a PNG with headless Chromium (the README's screenshot).

Usage::

    .venv/bin/python scripts/screenshot_report.py RUN_DIR [--out FILE.png] [--width 1200]
        [--height 1600] [--max-kb 400]

``RUN_DIR`` is a run directory (its ``report/index.html`` is shot) or a report page itself.
Chromium (Debian: ``apt-get install chromium``) draws the page's first ``--width x --height``
pixels; the PNG is then reduced to a 256-colour palette when it is larger than ``--max-kb``
(a report is mostly flat colour and line art, so the palette loses little), and the script
fails if it is still too large. Nothing is fetched: the page is self-contained.
"""

from __future__ import annotations

import argparse
import io
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--hide-scrollbars",
)


def find_chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    raise SystemExit("screenshot_report: Chromium not found (on Debian: apt-get install chromium)")


def screenshot(page: Path, out: Path, *, width: int, height: int, max_kb: int) -> Path:
    """Shoot ``page`` into ``out`` (PNG, at most ``max_kb`` KB) and return ``out``."""
    from PIL import Image

    chromium = find_chromium()
    with tempfile.TemporaryDirectory(prefix="screenshot-") as profile:
        raw = Path(profile) / "shot.png"
        command = [
            chromium,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={Path(profile) / 'profile'}",
            f"--window-size={width},{height}",
            f"--screenshot={raw}",
            page.resolve().as_uri(),
        ]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120, check=False)
        if done.returncode != 0 or not raw.is_file():
            raise SystemExit(
                f"screenshot_report: Chromium failed (exit {done.returncode}): "
                f"{done.stderr.strip()[-500:]}"
            )
        data = raw.read_bytes()
    if len(data) > max_kb * 1024:
        image = Image.open(io.BytesIO(data)).convert("RGB")
        buffer = io.BytesIO()
        image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            buffer, format="PNG", optimize=True
        )
        data = buffer.getvalue()
    if len(data) > max_kb * 1024:
        raise SystemExit(
            f"screenshot_report: {len(data) // 1024} KB is over --max-kb {max_kb}; shoot a "
            "smaller window"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="run directory, or a report's index.html")
    parser.add_argument(
        "--out", type=Path, default=None, help="PNG file (default: RUN/report/screenshot.png)"
    )
    parser.add_argument("--width", type=int, default=1200)
    parser.add_argument("--height", type=int, default=1600)
    parser.add_argument("--max-kb", type=int, default=400)
    args = parser.parse_args(argv)
    page = args.run if args.run.suffix == ".html" else args.run / "report" / "index.html"
    if not page.is_file():
        print(f"screenshot_report: no report page at {page}", file=sys.stderr)
        return 2
    out = args.out or page.parent / "screenshot.png"
    path = screenshot(page, out, width=args.width, height=args.height, max_kb=args.max_kb)
    print(f"{path} ({path.stat().st_size // 1024} KB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
