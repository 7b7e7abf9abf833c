"""A real headless Chromium (Debian's package) driven by Playwright, for the report tests."""

from __future__ import annotations

import contextlib
import shutil
from collections.abc import Iterator

import pytest

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


def chromium_path() -> str:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    pytest.fail("Debian's chromium is not installed (tests/run installs it)")


@contextlib.contextmanager
def chromium_page() -> Iterator[object]:
    """A fresh page in a new headless Chromium; closed on exit."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1800})
            yield page
        finally:
            browser.close()


def click_scatter_point(page, div_id: str, index: int) -> None:
    """Click (real mouse event) on point ``index`` of the first trace of a 2-D plotly scatter."""
    box = page.evaluate(
        """([divId, i]) => {
            const gd = document.getElementById(divId);
            const fl = gd._fullLayout;
            const x = fl.xaxis.l2p(gd.data[0].x[i]) + fl._size.l;
            const y = fl.yaxis.l2p(gd.data[0].y[i]) + fl._size.t;
            const r = gd.getBoundingClientRect();
            return {x: r.left + x, y: r.top + y};
        }""",
        [div_id, index],
    )
    page.mouse.move(box["x"], box["y"])
    page.wait_for_timeout(150)
    page.mouse.click(box["x"], box["y"])
