"""The page (service/static/): in a real headless browser (Playwright driving Debian's
chromium) against a real ``segsim serve``. The new-case form is built from the schema the
service publishes, with units and the reference case's values; a bad value's 422 shows
beside its field; a case submitted from it runs and its view draws the metrics; a sweep's
table sorts on a click; a service with a token has the page ask for it.

Screenshots of each view go to ``$SEGSIM_SCREENSHOTS`` (default: the test's tmp_path).
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import httpx
import pytest

from solver.io.metrics import read_metrics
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
    url, data, _ = server
    page.goto(f"{url}/#/new")
    u0 = row(page, "drive.u0")
    u0.locator("input").wait_for()
    # every field from the published schema: its units, its description, its bounds, and
    # the reference case's value (the schema's default where the case sets none)
    assert u0.locator(".units").inner_text() == "m/s"
    assert "bulk-velocity amplitude" in u0.locator(".desc").inner_text()
    assert u0.locator("input").input_value() == "0.51"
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

    # drive.u0 of its own: test_client.py submits the reduced case itself to this server,
    # and one finished already would have no run to follow (the bed is the same one)
    fill(page, {"species[0].diameter": 0.002, "drive.u0": 0.45})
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
    # the segregation index drawn is the store's, number for number (JSON carries doubles
    # exactly)
    drawn = json.loads(page.locator("#plots svg.plot").first.get_attribute("data-series"))
    store = read_metrics(data / "cases" / cid / "out" / "metrics.zarr")
    assert drawn[0] == store["segregation_index"].tolist()


@pytest.mark.mpi
def test_a_running_case_is_cancelled_from_its_view(server, page):
    """Cancel on a running case's view: its run stops, the view says cancelled and offers
    Resume."""
    url, _, _ = server
    from service.jobs import case_from_base

    body = case_from_base({"base": "oscillating_pipe",
                           "set": {**REDUCED, "drive.u0": 0.35, "run.periods": 3.0}})
    r = httpx.post(f"{url}/cases", json=body, timeout=30)
    assert r.status_code == 202, r.text
    cid = r.json()["id"]
    page.goto(f"{url}/#/cases/{cid}")
    page.locator("#c-head .progress", has_text="t/T").wait_for(timeout=240_000)
    page.get_by_role("button", name="Cancel").click()
    page.locator("#c-head .state.cancelled").wait_for(timeout=60_000)
    assert not page.locator("#c-resume").is_disabled()
    assert page.locator("#c-cancel").is_disabled()
    assert httpx.get(f"{url}/cases/{cid}", timeout=30).json()["state"] == "cancelled"


@pytest.mark.mpi
def test_the_sweep_view_sorts_its_table_and_plots_a_metric(server, page, shots):
    url, _, _ = server
    page.goto(f"{url}/#/new-sweep")
    page.locator("#sweep-name").fill("page-u0")
    page.locator("#sweep-set").fill("\n".join(f"{k} = {str(v).lower()}"
                                              for k, v in REDUCED.items()))
    # a value the case schema refuses: its 422 (naming drive.u0) beside the axis' values
    page.locator(".axis-values").fill("-1, 0.3")
    page.get_by_role("button", name="Submit the sweep").click()
    row(page, "axis[0].values").locator(":scope > .err").filter(
        has_text="drive.u0: must be >= 0").wait_for()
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


#: The API's answers for the views below, as a two-axis sweep and a settling case give them.
HEALTH = {"status": "ok", "scheduler": "tcp://127.0.0.1:1", "scheduler_reachable": True,
          "workers": 1, "mpi_slots": 2.0, "free_disk_bytes": 10**10, "jobs": {}}
SWEEP_ID, CASE_ID = "0123456789abcdef", "fedcba9876543210"


def _sweep_answers() -> tuple[dict, dict]:
    grid = [(u0, period) for u0 in (0.3, 0.6) for period in (0.18, 0.36)]
    index = {g: 0.1 + g[0] * g[1] for g in grid}           # rises with both axes
    cases = [{"case_id": f"{i:016x}", "state": "finished", "values": {"u0": u0, "period": p},
              "segregation_index": index[(u0, p)], "links": {"self": f"/cases/{i:016x}"}}
             for i, (u0, p) in enumerate(grid)]
    view = {"id": SWEEP_ID, "kind": "sweep", "state": "finished", "name": "two-axes",
            "n_cases": 4, "dims": ["u0", "period"], "cases": cases, "figures": {},
            "links": {"self": f"/sweeps/{SWEEP_ID}", "metrics": f"/sweeps/{SWEEP_ID}/metrics"}}
    nested = [[index[(u0, p)] for p in (0.18, 0.36)] for u0 in (0.3, 0.6)]
    metrics = {"attrs": {}, "coords": {
        "u0": {"dims": ["u0"], "units": "m/s", "dtype": "f8", "data": [0.3, 0.6]},
        "period": {"dims": ["period"], "units": "s", "dtype": "f8", "data": [0.18, 0.36]},
        "species": {"dims": ["species"], "units": "1", "dtype": "U1", "data": ["S", "L"]}},
        "variables": {
            "segregation_index": {"dims": ["u0", "period"], "units": "1", "dtype": "f8",
                                  "data": nested},
            "mean_height": {"dims": ["u0", "period", "species"], "units": "m", "dtype": "f8",
                            "data": [[[0.001, 0.002], [0.001, None]]] * 2},
            "case_id": {"dims": ["u0", "period"], "dtype": "U16",
                        "data": [[c["case_id"] for c in cases[:2]],
                                 [c["case_id"] for c in cases[2:]]]}}}
    return view, metrics


def test_the_views_draw_what_the_api_answers(page, shots):
    """The page's own logic on answers made here (no service; the page's files from the
    package): a two-axis sweep's plot has a line per value of the other axis, a blank
    (NaN) metric sorts last; a settling case shows its bed's settle."""
    import json
    from importlib import resources

    view, metrics = _sweep_answers()
    case = {"id": CASE_ID, "kind": "case", "state": "settling", "name": "oscillating_pipe",
            "progress": {"time_s": 0.1, "target_time_s": 0.3, "eta_s": 5.0},
            "links": {"self": f"/cases/{CASE_ID}"}, "figures": {}}
    answers = {"/health": HEALTH, f"/sweeps/{SWEEP_ID}": view,
               f"/sweeps/{SWEEP_ID}/metrics": metrics, f"/cases/{CASE_ID}": case}
    static = resources.files("service") / "static"

    def answer(route):
        path = route.request.url.split("://", 1)[1].partition("/")[2].partition("?")[0]
        path = f"/{path}"
        if path == "/":
            return route.fulfill(body=(static / "index.html").read_text(),
                                 content_type="text/html")
        if path.startswith("/static/"):
            return route.fulfill(body=(static / path[8:]).read_text(),
                                 content_type="text/javascript")
        if path in answers:
            return route.fulfill(body=json.dumps(answers[path]),
                                 content_type="application/json")
        return route.fulfill(status=404, body='{"detail": "no"}',
                             content_type="application/json")

    page.route("http://segsim.test/**", answer)
    page.goto(f"http://segsim.test/#/sweeps/{SWEEP_ID}")
    page.wait_for_function("() => +document.querySelector('#s-plot svg.plot')"
                           "?.dataset.points === 4")
    legend = page.locator("#s-plot .legend text").all_text_contents()
    assert legend == ["period = 0.18", "period = 0.36"]
    assert page.locator("#s-axis option").all_text_contents() == ["u0 (m/s)", "period (s)"]
    page.locator("#s-axis").select_option("period")
    page.wait_for_function("() => [...document.querySelectorAll('#s-plot .legend text')]"
                           ".map(t => t.textContent).join() === 'u0 = 0.3,u0 = 0.6'")
    page.locator("#sweep-table th", has_text="mean_height L").click()
    cells = page.locator("#sweep-table tbody tr td:nth-child(7)").all_inner_texts()
    assert cells == ["0.002", "0.002", "–", "–"]           # the blanks last
    page.screenshot(path=shots / "sweep-two-axes.png", full_page=True)

    page.goto(f"http://segsim.test/#/cases/{CASE_ID}")
    progress = page.locator("#c-head .progress")
    progress.filter(has_text="bed settle 0.10 / 0.30 s, ETA 5 s").wait_for()
    assert page.locator("#c-head .state.settling").count() == 1
    assert not page.locator("#c-cancel").is_disabled()
    assert page.locator("#c-resume").is_disabled()
