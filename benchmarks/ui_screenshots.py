"""Screenshots of the dashboard's main pages, at 1280×800, for the documentation (docs/images/dashboard_*.png).

    python benchmarks/ui_screenshots.py                  # into docs/images/
    python benchmarks/ui_screenshots.py --out /tmp/shots

Starts `dse serve` (one worker) on a fresh SQLite file, designs the paper's G_b three ways and runs a study of it,
then photographs, in Debian's headless Chromium: a design's page (top, and its results further down), a design
while it runs (G_b from the paper's LMI start, a few iterations in), the designs list, a study, and the submit page
showing a field's error. Takes two to three minutes on 2 cores.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from ui_support import VIEWPORT, browser, gb, seed_designs, seed_study, server

from dse_engine import paper_document

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "images")
    out = parser.parse_args().out
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch, server(Path(scratch)) as client, browser() as chromium:
        ids = seed_designs(client)
        study_id = seed_study(client)
        page = chromium.new_page(viewport=VIEWPORT)
        base = str(client.base_url)

        def shoot(name: str, path: str, *, scroll_to: str | None = None) -> None:
            page.goto(base + path)
            page.wait_for_load_state("networkidle")
            if scroll_to is not None:
                page.evaluate(f"document.querySelector('{scroll_to}').scrollIntoView({{block: 'start'}})")
            page.screenshot(path=out / f"dashboard_{name}.png")
            print(f"wrote {out / f'dashboard_{name}.png'}")

        shoot("design", f"/ui/designs/{ids['min_variance']}")
        shoot("design_results", f"/ui/designs/{ids['min_variance']}", scroll_to="#checks-heading")
        shoot("designs", "/ui/designs")
        shoot("study", f"/ui/studies/{study_id}")

        page.goto(f"{base}/ui/submit?example=gb")
        nodes = paper_document("gb")["nodes"]
        nodes[2]["C"] = [[0, 0, 1]]  # a row of 3 entries for a plant of 5 states
        page.get_by_label("nodes").fill(json.dumps(nodes))
        page.get_by_role("button", name="Submit the design").click()
        page.screenshot(path=out / "dashboard_submit_error.png")
        print(f"wrote {out / 'dashboard_submit_error.png'}")

        running = client.post("/designs", json=gb(start="lmi")).json()["id"]
        page.goto(f"{base}/ui/designs/{running}")
        page.wait_for_function("document.querySelectorAll('#history tr').length >= 4", timeout=120_000)
        page.screenshot(path=out / "dashboard_live.png")
        print(f"wrote {out / 'dashboard_live.png'}")
        client.post(f"/designs/{running}/cancel")


if __name__ == "__main__":
    main()
