"""Benchmark: how long each tab of the shipped layout takes to be drawn in Lichtblick.

Opens TRACE in a Lichtblick web build (headless Chromium through Playwright, software
rendering, 1920x1080, timezone UTC), imports ``traces/foxglove-layout.json``, opens a tab, and
takes a screenshot every half second: a tab is *drawn* at the last change before six unchanged
screenshots (3 s). Then it jumps to a point of the timeline (``--seek``, a fraction of the run)
and times the same. Each tab in a fresh browser, ``--repeats`` times; prints the median and the
range per tab, and keeps the last screenshots in ``--shots``.

Needs what ``docs/traces.md`` lists: a Lichtblick web build (``yarn web:build:prod`` in a
checkout of github.com/lichtblick-suite/lichtblick: its ``web/.webpack`` folder), Playwright
for Python (``pip install playwright``) and a Chromium (``apt install chromium``).

    python benchmarks/bench_viewer.py TRACE --app-dir LICHTBLICK/web/.webpack
        [--repeats 3] [--seek 0.6] [--layout JSON] [--chromium PATH] [--shots DIR]
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import http.server
import json
import shutil
import statistics
import tempfile
import threading
import time
from pathlib import Path

LAYOUT = Path(__file__).resolve().parent.parent / "traces" / "foxglove-layout.json"
_STILL = 6  # unchanged screenshots, half a second apart, that end a measurement


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def end_headers(self) -> None:
        self.send_header("Access-Control-Allow-Origin", "*")  # the app fetches the trace
        super().end_headers()

    def log_message(self, *args: object) -> None:
        pass


def _serve(folder: Path) -> str:
    server = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(_Quiet, directory=str(folder))
    )
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return f"http://127.0.0.1:{server.server_address[1]}"


def _offer(page, url: str, name: str, mime: str) -> None:
    """The next file picker returns the file at ``url`` (what "Open local file" asks for)."""
    page.evaluate(
        """async ([url, name, mime]) => {
            const blob = await (await fetch(url)).blob();
            const file = new File([blob], name, {type: mime});
            const handle = {kind: "file", name, getFile: async () => file,
                            queryPermission: async () => "granted",
                            requestPermission: async () => "granted"};
            window.showOpenFilePicker = async () => [handle];
        }""",
        [url, name, mime],
    )


def _settle(page, t0: float, limit: float) -> float:
    last, same, changed = None, 0, 0.0
    while time.monotonic() - t0 < limit and same < _STILL:
        digest = hashlib.md5(page.screenshot()).hexdigest()
        if digest == last:
            same += 1
        else:
            last, same, changed = digest, 0, time.monotonic() - t0
        page.wait_for_timeout(500)
    return changed


def _tabs(layout: Path) -> list[str]:
    """The layout's tab titles, in order (its Tab panel's)."""
    configs = json.loads(layout.read_text(encoding="utf-8"))["configById"]
    (tab_panel,) = [c for k, c in configs.items() if k.startswith("Tab!")]
    return [t["title"] for t in tab_panel["tabs"]]


def _once(pw, args, app: str, data: str, trace: str, tab: int, name: str) -> tuple[float, float]:
    browser = pw.chromium.launch(
        executable_path=args.chromium,
        headless=True,
        args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
    )
    try:
        page = browser.new_context(
            viewport={"width": 1920, "height": 1080}, timezone_id="UTC"
        ).new_page()
        page.goto(app)
        page.get_by_text("Open local file(s)").first.wait_for(timeout=60_000)
        _offer(page, f"{data}/{trace}", trace, "application/octet-stream")
        page.get_by_text("Open local file(s)").first.click()
        page.wait_for_timeout(1500)
        _offer(page, f"{data}/layout.json", "foxglove-layout.json", "application/json")
        page.get_by_test_id("layouts-left").click()
        page.wait_for_timeout(500)
        button = page.get_by_text("Import from file…")
        if button.count() == 0:
            button = page.get_by_label("Import layout")
        t0 = time.monotonic()
        button.first.click()
        page.wait_for_timeout(800)
        close = page.get_by_test_id("sidebar-close-left")
        if close.count():
            close.first.click()
        if tab:
            page.wait_for_timeout(300)
            t0 = time.monotonic()
            page.locator("[data-testid=toolbar-tab]").nth(tab).click()
        opened = _settle(page, t0, args.limit)
        page.screenshot(path=str(args.shots / f"{name.lower()}.png"))
        bars = page.evaluate(
            """() => [...document.querySelectorAll('[class*="Scrubber"], [class*="scrubber"]')]
                .map(e => e.getBoundingClientRect()).map(b => [b.x, b.y, b.width, b.height])"""
        )
        x, y, w, h = next(b for b in bars if b[2] > 500 and b[3] > 0)
        t0 = time.monotonic()
        page.mouse.click(x + w * args.seek, y + h / 2)
        jumped = _settle(page, t0, args.limit)
        page.screenshot(path=str(args.shots / f"{name.lower()}-seek.png"))
        return opened, jumped
    finally:
        browser.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("trace", type=Path)
    parser.add_argument("--app-dir", type=Path, required=True, help="Lichtblick's web build")
    parser.add_argument("--layout", type=Path, default=LAYOUT, help="default: the shipped one")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seek", type=float, default=0.6, help="where to jump (0..1)")
    parser.add_argument("--limit", type=float, default=240.0, help="seconds before giving up")
    parser.add_argument(
        "--chromium", default=shutil.which("chromium") or "/usr/lib/chromium/chromium"
    )
    parser.add_argument("--shots", type=Path, default=Path(tempfile.gettempdir()) / "bench-viewer")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright  # an optional dependency: only here

    args.shots.mkdir(parents=True, exist_ok=True)
    data_dir = Path(tempfile.mkdtemp(prefix="bench-viewer-data-"))
    shutil.copy(args.trace, data_dir / args.trace.name)
    shutil.copy(args.layout, data_dir / "layout.json")
    app, data = _serve(args.app_dir), _serve(data_dir)
    print(f"{args.trace}: {args.trace.stat().st_size / 1e6:.2f} MB, {args.repeats} runs per tab")
    with sync_playwright() as pw:
        for tab, name in enumerate(_tabs(args.layout)):
            runs = [
                _once(pw, args, app, data, args.trace.name, tab, name) for _ in range(args.repeats)
            ]
            for what, values in (
                ("opened", [r[0] for r in runs]),
                ("after a jump", [r[1] for r in runs]),
            ):
                print(
                    f"{name:9s} {what:13s} median {statistics.median(values):5.1f} s"
                    f"  ({min(values):.1f}-{max(values):.1f})"
                )
    print(f"screenshots: {args.shots}")


if __name__ == "__main__":
    main()
