"""The page (service/static/): in a real headless browser (Playwright driving Debian's
chromium) against a real ``segsim serve``. The new-case form is built from the schema the
service publishes, with units and the reference case's values; a bad value's 422 shows
beside its field; a case submitted from it runs and its view draws the metrics; a sweep's
table sorts on a click; a service with a token has the page ask for it.

Screenshots of each view go to ``$SEGSIM_SCREENSHOTS`` (default: the test's tmp_path).
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import httpx
import pytest

from tests.service.conftest import serving
from tests.service.test_api_contract import REDUCED

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None,
                                reason="no chromium (.ci/run installs Debian's)")
sync_api = pytest.importorskip("playwright.sync_api",
                               reason="no playwright (pip install -e '.[test]')")


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        yield b
        b.close()


@pytest.fixture
def page(browser):
    """A fresh tab (its own sessionStorage) whose script errors fail the test."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    tab = context.new_page()
    tab.set_default_timeout(30_000)
    errors: list[str] = []
    tab.on("pageerror", lambda e: errors.append(str(e)))
    yield tab
    context.close()
    assert not errors, errors


@pytest.fixture
def shots(tmp_path) -> Path:
    d = Path(os.environ.get("SEGSIM_SCREENSHOTS", tmp_path))
    d.mkdir(parents=True, exist_ok=True)
    return d


def row(page, field: str):
    return page.locator(f'[data-field="{field}"]')


def fill(page, fields: dict) -> None:
    """Set the form's fields as a person would: type into inputs, choose in selects."""
    for name, value in fields.items():
        box = page.locator(f'[name="{name}"]')
        if box.evaluate("e => e.tagName") == "SELECT":
            box.select_option(str(value).lower() if isinstance(value, bool) else str(value))
        else:
            box.fill(str(value))


@pytest.mark.mpi
def test_the_case_form_submits_a_case_whose_view_draws_its_metrics(server, page, shots):
    url, _, _ = server
    page.goto(f"{url}/#/new")
    u0 = row(page, "drive.u0")
    u0.locator("input").wait_for()
    # every field from the published schema: its units, its description, its bounds, and
    # the reference case's value (the schema's default where the case sets none)
    assert u0.locator(".units").inner_text() == "m/s"
    assert "bulk-velocity amplitude" in u0.locator(".desc").inner_text()
    assert u0.locator("input").input_value() == "0.6"
    assert row(page, "species[1].density").locator(".units").inner_text() == "kg/m³"
    assert row(page, "species[0].count").locator("input").input_value() == "1067"
    assert "≤ 1" in row(page, "species[0].diameter").locator(".bounds").inner_text()
    assert "default" in row(page, "contact.k_t_ratio").locator("input").get_attribute(
        "placeholder")
    assert row(page, "coupling.forces.drag").count() == 1          # a nested section
    page.screenshot(path=shots / "new-case.png", full_page=True)

    # a bad value: the service's 422 shows beside the field, nothing is created
    fill(page, {**REDUCED, "species[0].diameter": -0.002})
    page.get_by_role("button", name="Submit the case").click()
    err = row(page, "species[0].diameter").locator(":scope > .err")
    err.filter(has_text="must be > 0").wait_for()
    assert "invalid" in row(page, "species[0].diameter").get_attribute("class")
    page.screenshot(path=shots / "new-case-422.png")
    assert "#/new" in page.url

    fill(page, {"species[0].diameter": 0.002})
    page.get_by_role("button", name="Submit the case").click()
    page.wait_for_url("**/#/cases/*")
    cid = page.url.rsplit("/", 1)[1]
    view = httpx.get(f"{url}/cases/{cid}", timeout=30).json()
    assert view["name"] == "oscillating_pipe"
    # the view follows the case: its run's t/T, steps/s and ETA; to its end, then draws
    # its metrics from /metrics
    running = page.locator("#c-head .progress", has_text="t/T")
    running.wait_for(timeout=240_000)
    assert "steps/s" in running.inner_text() or "ETA" in running.inner_text()
    assert not page.locator("#c-cancel").is_disabled()
    page.screenshot(path=shots / "case-running.png")
    page.locator("#c-head .state.finished").wait_for(timeout=240_000)
    page.wait_for_function("() => { const p = document.querySelectorAll('#plots svg.plot');"
                           " return p.length >= 5 && +p[0].dataset.points > 1; }")
    titles = page.locator("#plots .plot-title").all_text_contents()
    assert titles[0] == "segregation index" and "vertical distribution" in " ".join(titles)
    assert page.locator("#more-plots svg.plot").count() >= 1    # the bed quantities, ...
    assert page.locator("#c-cancel").is_disabled()
    assert page.locator("#c-links a", has_text="metrics.zarr.zip").count() == 1
    page.screenshot(path=shots / "case.png", full_page=True)


@pytest.mark.mpi
def test_the_sweep_view_sorts_its_table_and_plots_a_metric(server, page, shots):
    url, _, _ = server
    page.goto(f"{url}/#/new-sweep")
    page.locator("#sweep-name").fill("page-u0")
    page.locator("#sweep-set").fill("\n".join(f"{k} = {str(v).lower()}"
                                              for k, v in REDUCED.items()))
    page.locator(".axis-values").fill("0.3, 0.15")
    page.get_by_role("button", name="Submit the sweep").click()
    page.wait_for_url("**/#/sweeps/*")
    page.locator("#sweep-table").wait_for()

    def column(n: int) -> list[str]:
        return page.locator(f"#sweep-table tbody tr td:nth-child({n})").all_inner_texts()

    assert column(2) == ["0.3", "0.15"]                    # as the axis gave them
    page.locator("#sweep-table th", has_text="u0").click()
    assert column(2) == ["0.15", "0.3"]
    page.locator("#sweep-table th", has_text="u0").click()
    assert column(2) == ["0.3", "0.15"]
    assert "desc" in page.locator("#sweep-table th", has_text="u0").get_attribute("class")
    # once its cases have finished: their final metrics in the table, and a plot
    page.locator("#s-head .state.finished").wait_for(timeout=240_000)
    page.wait_for_function("() => +document.querySelector('#s-plot svg.plot')"
                           "?.dataset.points === 2")
    header = page.locator("#sweep-table th").all_inner_texts()
    assert any(h.startswith("segregation_index") for h in header)
    assert any(h.startswith("mean_height S") for h in header)
    page.locator("#sweep-table th", has_text="segregation_index").first.click()
    i = next(n for n, h in enumerate(header, 1) if h.startswith("segregation_index"))
    values = [float(v) for v in column(i)]
    assert values == sorted(values)
    page.screenshot(path=shots / "sweep.png", full_page=True)


def test_the_page_asks_for_the_token_and_sends_it(tmp_path, page, shots):
    """A service with a token answers the page's POST 401: the page asks for the token,
    keeps it for the tab and sends it; a wrong one is asked for again. (The case is
    refused as invalid, so nothing runs.)"""
    with serving(tmp_path, {"SEGSIM_API_TOKEN": "s3cret"}) as (url, _, _):
        page.goto(f"{url}/#/new")
        row(page, "drive.u0").locator("input").wait_for()
        fill(page, {"drive.u0": -1})
        page.get_by_role("button", name="Submit the case").click()
        page.locator("#token-input").wait_for()
        assert "needs its token" in page.locator("#token-why").inner_text()
        page.screenshot(path=shots / "token.png")
        page.locator("#token-input").fill("wrong")
        page.get_by_role("button", name="Use this token").click()
        page.locator("#token-why", has_text="refused that token").wait_for()
        page.locator("#token-input").fill("s3cret")
        page.get_by_role("button", name="Use this token").click()
        row(page, "drive.u0").locator(":scope > .err").filter(
            has_text="must be >= 0").wait_for()
        assert page.evaluate("sessionStorage.getItem('segsim.token')") == "s3cret"
        assert page.locator("#token").is_hidden()
