"""A design's dashboard page in the browser: how much it weighs and how long it takes to show.

    python benchmarks/ui_page_benchmark.py              # 5 loads
    python benchmarks/ui_page_benchmark.py --runs 10

Starts `dse serve` (one worker) on a fresh SQLite file, designs the paper's G_b three ways (the page measured is the
least-variance one: the most it shows, with the per-node chart, the floors and the comparison with the Kalman
baselines), then loads its page in Debian's headless Chromium, each time in a fresh browser context (no cache):

- weight: the bytes of every resource the page loads (the HTML, style sheet, scripts, pictures and fragments, as
  the Resource Timing API counts their bodies), with the window tall enough that every lazy picture loads;
- time at 1280×800: from the navigation's start to its load event, and to the page's last fragment (the comparison
  with other designs) being shown.

The goals are ≤ 300 KB and ≤ 1 s; they are printed, not asserted. Min / median / max over the runs.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path
from typing import Any

from ui_support import VIEWPORT, browser, seed_designs, server

WEIGHT_GOAL_KB, TIME_GOAL_S = 300, 1.0
# The body bytes of the document and every resource it loaded, as the browser counted them.
WEIGHT = """() => performance.getEntriesByType('navigation').concat(performance.getEntriesByType('resource'))
    .reduce((total, entry) => total + entry.decodedBodySize, 0)"""
SHOWN = "() => !document.body.innerText.includes('Looking for them')"


def weight_kb(chromium: Any, url: str) -> float:
    context = chromium.new_context(viewport={"width": 1280, "height": 4000})
    page = context.new_page()
    page.goto(url)
    page.wait_for_load_state("networkidle")
    total = page.evaluate(WEIGHT) / 1024
    context.close()
    return total


def times(chromium: Any, url: str) -> tuple[float, float]:
    """Seconds from the navigation's start to the load event and to the last fragment shown."""
    context = chromium.new_context(viewport=VIEWPORT)
    page = context.new_page()
    page.goto(url)
    page.wait_for_function(SHOWN)
    shown = page.evaluate("performance.now()") / 1000
    load = page.evaluate("performance.getEntriesByType('navigation')[0].loadEventEnd") / 1000
    context.close()
    return load, shown


def summary(name: str, values: list[float], unit: str, goal: float) -> None:
    low, middle, high = min(values), statistics.median(values), max(values)
    verdict = "within" if middle <= goal else "OVER"
    figures = f"min {low:.3f} / median {middle:.3f} / max {high:.3f} {unit}"
    print(f"{name}: {figures} — {verdict} the goal of {goal:g} {unit}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    runs = parser.parse_args().runs
    with tempfile.TemporaryDirectory() as scratch, server(Path(scratch)) as client, browser() as chromium:
        url = f"{client.base_url}/ui/designs/{seed_designs(client)['min_variance']}"
        weights, loads, shown = [], [], []
        for run in range(runs):
            weights.append(weight_kb(chromium, url))
            load, last = times(chromium, url)
            loads.append(load)
            shown.append(last)
            print(f"run {run + 1}: {weights[-1]:.1f} KB, load event {load:.3f} s, last fragment {last:.3f} s")
        summary("weight", weights, "KB", WEIGHT_GOAL_KB)
        summary("load event", loads, "s", TIME_GOAL_S)
        summary("last fragment shown", shown, "s", TIME_GOAL_S)


if __name__ == "__main__":
    main()
