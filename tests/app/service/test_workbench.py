"""The workbench page at ``GET /`` in a real headless Chromium against a real ``terrex serve``:
upload a map with progress, see its costmap, read a cell, click start and goal and see the
path (in the DOM and as changed pixels), compare two robots, a bad file's message, a train
job's live progress and its model card, cancelling a transfer job, keyboard planning, a
1024² costmap drawn within 1 s, the page weight, phone width, and the token session.

``TERREX_WORKBENCH_FIGURES=docs/figures`` saves the screenshots for the docs.
"""

from __future__ import annotations

import base64
import gzip
import json
import os
import re

import httpx
import numpy as np
import pytest

from tests.testkit.browser import DESKTOP, PHONE, Browser, browser_paths
from tests.testkit.service import Server, map_json, npy, upload_model
from tests.testkit.timing import load_per_core

FIGURES = os.environ.get("TERREX_WORKBENCH_FIGURES")
PAGE_WEIGHT_LIMIT = 300 * 1024  # bytes, gzip-compressed, libraries included
DRAW_LIMIT_MS = 1000.0
TOKEN = "workbench-test-token"


def bump_map(size: int = 64) -> dict:
    """A native JSON map with a 0.3 m bump in the middle and flat `a`, `b` layers (both demo robots score it)."""
    y, x = np.mgrid[0:size, 0:size] * 0.075
    centre = size * 0.075 / 2
    z = 0.3 * np.exp(-((x - centre) ** 2 + (y - centre) ** 2) / 0.5)
    return map_json(z, a=np.zeros_like(z), b=np.zeros_like(z))


@pytest.fixture(scope="module")
def live(tmp_path_factory, model_dirs):
    server = Server(tmp_path_factory.mktemp("workbench") / "data").start()
    with server.client() as client:
        for robot, folder in model_dirs.items():
            assert upload_model(client, robot, folder).status_code == 201
            client.put(f"/v1/models/{robot}/aliases/default", json={"version": 1})
    yield server
    server.stop()


@pytest.fixture(scope="module")
def browser():
    browser_paths()
    chrome = Browser()
    yield chrome
    chrome.quit()


@pytest.fixture
def page(browser, live):
    """The workbench freshly loaded at desktop size."""
    browser.size(*DESKTOP)
    browser.driver.get(live.url("/"))
    browser.wait(lambda: browser.js("return document.body.dataset.ready"), what="the page to load its lists")
    yield browser
    assert browser.script_errors() == []


def by_id(browser, element_id: str):
    return browser.driver.find_element("id", element_id)


def select(browser, element_id: str, value: str) -> None:
    """Choose ``value`` in the select ``element_id`` as a user would, once it offers it. The page
    rebuilds a select's options whenever its lists refresh (after an upload, a job's end): an
    option found just before a rebuild is stale (a StaleElementReferenceException of the train
    job test, beside two busy loops), so the choice is tried again until it holds; a rebuild keeps
    the value chosen."""
    from selenium.common.exceptions import NoSuchElementException, StaleElementReferenceException
    from selenium.webdriver.support.ui import Select

    def chosen() -> bool:
        try:
            Select(by_id(browser, element_id)).select_by_value(value)
            return by_id(browser, element_id).get_attribute("value") == value
        except (NoSuchElementException, StaleElementReferenceException):
            return False

    browser.wait(chosen, what=f"{value!r} chosen in #{element_id}")


def tab(browser, name: str) -> None:
    by_id(browser, f"tab-{name}").click()


def submit_files(browser, form: str, paths) -> None:
    """Choose files in the upload form ``form`` (map-upload, run-upload) and submit it."""
    node = by_id(browser, form)
    node.find_element("css selector", "input[type=file]").send_keys("\n".join(str(p) for p in paths))
    node.find_element("css selector", "button[type=submit]").click()


def upload_outcome(browser, form: str) -> tuple[str, str]:
    """(note, error) of an upload form once one of them says the upload ended."""
    def ended() -> tuple[str, str] | None:
        # both read in one script, so the pair is one state of the page (read one by one, the
        # note could still say "uploading…" when the error that replaced it was read)
        note, error = browser.js("const form = document.getElementById(arguments[0]);"
                                 "return ['.note', '.error'].map(s => form.querySelector(s).textContent.trim())", form)
        return (note, error) if note.startswith("stored") or error else None
    return browser.wait(ended, what=f"the {form} to end")


def show_costmap(browser, map_id: str, scorer: str) -> str:
    """Show a map's costmap in the viewer; returns the drawn costmap's id."""
    browser.wait(lambda: browser.js(f"return [...document.getElementById('view-map').options].some(o => o.value === '{map_id}')"),
                 what="the map in the viewer's list")
    select(browser, "view-map", map_id)
    select(browser, "view-scorer", scorer)
    browser.js("document.getElementById('costmap-canvas').dataset.drawn = ''")
    browser.driver.find_element("css selector", "#view-form button[type=submit]").click()
    return browser.wait(lambda: browser.js("return document.getElementById('costmap-canvas').dataset.drawn"),
                        what="the costmap to be drawn")


def canvas_box(browser) -> dict:
    return browser.js("const r = document.getElementById('costmap-canvas').getBoundingClientRect();"
                      "return {left: r.left, top: r.top, width: r.width, height: r.height,"
                      " cells: [document.getElementById('costmap-canvas').width, document.getElementById('costmap-canvas').height]}")


def cell_point(box: dict, row: int, col: int) -> tuple[float, float]:
    """The client (screen) point at the centre of cell (row, col); row 0 is the bottom row."""
    width, height = box["cells"]
    return (box["left"] + (col + 0.5) / width * box["width"], box["top"] + (height - row - 0.5) / height * box["height"])


def pointer(browser, x: float, y: float, click: bool = False) -> None:
    """Move the pointer to client point (x, y) on the viewer (and click)."""
    from selenium.webdriver.common.action_chains import ActionChains

    viewport = by_id(browser, "viewport")
    v = browser.js("const r = arguments[0].getBoundingClientRect(); return [r.left + r.width / 2, r.top + r.height / 2]", viewport)
    chain = ActionChains(browser.driver).move_to_element_with_offset(viewport, round(x - v[0]), round(y - v[1]))
    (chain.click() if click else chain).perform()


def path_screen_points(browser, box: dict) -> list[list[tuple[float, float]]]:
    """Each drawn path's vertices as client points (from the SVG polyline's points)."""
    width, height = box["cells"]
    paths = browser.js("return [...document.querySelectorAll('polyline.path')].map(p => p.getAttribute('points'))")
    return [[(box["left"] + float(u) / width * box["width"], box["top"] + float(v) / height * box["height"])
             for u, v in (pair.split(",") for pair in points.split())] for points in paths]


def changed_fraction(before: np.ndarray, after: np.ndarray, vertices: list[tuple[float, float]],
                     margin_px: float = 14.0, step_px: float = 3.0) -> tuple[float, int]:
    """Share of points sampled every ``step_px`` along a polyline (leaving out ``margin_px``
    around its ends, where the start and goal marks are) whose pixel changed; and how many."""
    samples = []
    for (x0, y0), (x1, y1) in zip(vertices, vertices[1:]):
        n = max(1, int(np.hypot(x1 - x0, y1 - y0) / step_px))
        samples += [(x0 + (x1 - x0) * t, y0 + (y1 - y0) * t) for t in np.arange(n) / n]
    ends = (vertices[0], vertices[-1])
    samples = [(x, y) for x, y in samples if min(np.hypot(x - ex, y - ey) for ex, ey in ends) > margin_px]
    changed = [np.abs(after[int(y), int(x)].astype(int) - before[int(y), int(x)].astype(int)).max() > 40
               for x, y in samples]
    return (float(np.mean(changed)) if changed else 0.0), len(changed)


# --- served files (no browser) ----------------------------------------------------------------

def page_assets(client: httpx.Client) -> dict[str, bytes]:
    """The page and every asset it loads: links and scripts of the HTML, modules the scripts import."""
    html = client.get("/").text
    pending = re.findall(r'(?:href|src)="(/ui/[^"]+)"', html)
    assets = {"/": html.encode()}
    while pending:
        path = pending.pop()
        if path in assets:
            continue
        response = client.get(path)
        assert response.status_code == 200, path
        assets[path] = response.content
        if path.endswith(".js"):
            pending += ["/ui/" + name for name in re.findall(r'from "\./([a-z0-9_-]+\.js)"', response.text)]
    return assets


def test_page_weight_is_under_300_kb_compressed(live):
    with live.client() as client:
        assets = page_assets(client)
    compressed = {path: len(gzip.compress(body, compresslevel=9)) for path, body in assets.items()}
    total = sum(compressed.values())
    print(f"\nworkbench page weight: {total / 1024:.1f} KB gzip-compressed ({sum(map(len, assets.values())) / 1024:.1f} KB raw), "
          + ", ".join(f"{path} {size / 1024:.1f} KB" for path, size in sorted(compressed.items())))
    assert total < PAGE_WEIGHT_LIMIT
    from app.service.routes.ui import STATIC

    served = {path.rsplit("/", 1)[-1] for path in assets if path != "/"} | {"index.html"}
    assert served == {p.name for p in STATIC.iterdir()}, "every shipped asset is one the page loads"
    for path, body in assets.items():  # nothing is fetched from elsewhere
        assert "://" not in body.decode().replace("http://www.w3.org/2000/svg", ""), path


def test_page_and_assets_are_served_open_with_safe_headers(live):
    with live.client() as client:
        index = client.get("/")
        assert index.status_code == 200 and index.headers["content-type"].startswith("text/html")
        assert "default-src 'self'" in index.headers["content-security-policy"]
        script = client.get("/ui/app.js")
        assert script.status_code == 200 and script.headers["content-type"].startswith("text/javascript")
        assert client.get("/ui/style.css").headers["content-type"].startswith("text/css")
        for bad in ("/ui/nothing.js", "/ui/..%2Fapp.py", "/ui/%2E%2E%2Froutes%2Fui.py", "/ui/index.html"):
            response = client.get(bad)
            assert response.status_code in (404, 422), bad
            assert response.headers["content-type"].startswith("application/problem+json"), bad


def test_map_layer_as_npy(live):
    body = bump_map(32)
    with live.client() as client:
        map_id = client.post("/v1/maps", json=body).json()["id"]
        elevation = npy(client.get(f"/v1/maps/{map_id}/layers/elevation"))
        assert elevation.dtype == np.float32 and elevation.shape == (32, 32)
        np.testing.assert_array_equal(elevation, np.asarray(body["layers"]["elevation"], dtype=np.float32))
        missing = client.get(f"/v1/maps/{map_id}/layers/roughness")
        assert missing.status_code == 404 and "elevation, a, b" in missing.json()["detail"]


# --- in the browser ------------------------------------------------------------------------------

def test_upload_a_map_see_its_costmap_and_plan_by_clicking(page, live, tmp_path):
    map_file = tmp_path / "bump.json"
    map_file.write_text(json.dumps(bump_map()))
    submit_files(page, "map-upload", [map_file])
    note, error = upload_outcome(page, "map-upload")
    assert error == ""
    assert float(by_id(page, "map-progress").get_attribute("value")) == 1.0
    with live.client() as client:
        map_id = client.get("/v1/maps").json()["maps"][-1]["id"]
        assert note.startswith(f"stored map {map_id[:8]}: 64×64 cells")
        costmap_id = show_costmap(page, map_id, "robot:spot")
        costs = npy(client.get(f"/v1/costmaps/{costmap_id}?format=npy"))
    assert page.js("return document.getElementById('costmap-canvas').width") == 64

    # the value under the pointer is the costmap's at that cell (row 0 at the bottom)
    box = canvas_box(page)
    pointer(page, *cell_point(box, 40, 25))
    readout = page.js("return {...document.getElementById('readout').dataset}")
    assert (int(readout["row"]), int(readout["col"])) == (40, 25)
    assert float(readout["value"]) == pytest.approx(float(costs[40, 25]), rel=1e-6)
    assert "elevation" in by_id(page, "readout").text

    before = page.screenshot()
    pointer(page, *cell_point(box, 12, 12), click=True)
    pointer(page, *cell_point(box, 52, 50), click=True)
    page.wait(lambda: page.js("return document.querySelectorAll('polyline.path').length") == 1, what="the path")
    start = (float(by_id(page, "start-x").get_attribute("value")), float(by_id(page, "start-y").get_attribute("value")))
    assert start == pytest.approx((12.5 * 0.075, 12.5 * 0.075))
    shown_cost = float(page.js("return document.querySelector('polyline.path').dataset.cost"))
    with live.client() as client:
        expected = client.post("/v1/plans", json={"map_id": map_id, "robot": "spot", "start": {"x": start[0], "y": start[1]},
                                                  "goal": {"x": 50.5 * 0.075, "y": 52.5 * 0.075}}).json()
    assert expected["found"] and shown_cost == pytest.approx(expected["cost"])
    assert f"cost {expected['cost']:.3f}" in by_id(page, "plan-results").text
    after = page.screenshot()
    (vertices,) = path_screen_points(page, box)
    assert len(vertices) == len(expected["path"]["poses"])
    fraction, samples = changed_fraction(before, after, vertices)
    assert samples > 50 and fraction > 0.9, f"only {fraction:.0%} of {samples} pixels along the path changed"
    far = cell_point(box, 60, 2)  # a cell far from the path is as it was
    assert np.array_equal(before[int(far[1]), int(far[0])], after[int(far[1]), int(far[0])])

    # two robots' paths on one map
    select(page, "plan-compare", "robot:scarab2")
    by_id(page, "plan-form").find_element("css selector", "button[type=submit]").click()
    page.wait(lambda: page.js("return [...document.querySelectorAll('polyline.path')].map(p => p.dataset.scorer).join()")
              == "robot:spot,robot:scarab2", what="both robots' paths")
    results = page.js("return [...document.querySelectorAll('#plan-results li')].map(li => [li.dataset.scorer, li.dataset.cost])")
    assert [scorer for scorer, _ in results] == ["robot:spot", "robot:scarab2"]
    assert float(results[0][1]) == pytest.approx(expected["cost"])
    page.save(FIGURES, "workbench_costmap.png")


def redraw(browser, element_id: str, value: str) -> None:
    """Change a viewer control and wait for the costmap to be drawn again."""
    browser.js("document.getElementById('costmap-canvas').dataset.drawn = ''")
    select(browser, element_id, value)
    browser.wait(lambda: browser.js("return document.getElementById('costmap-canvas').dataset.drawn"),
                 what=f"the costmap drawn with {element_id}={value}")


def readout_at(browser, row: int, col: int) -> float:
    pointer(browser, *cell_point(canvas_box(browser), row, col))
    readout = browser.js("return {...document.getElementById('readout').dataset}")
    assert (int(readout["row"]), int(readout["col"])) == (row, col)
    return float(readout["value"])


def test_sigma_and_heading_views_where_the_model_has_them(page, live, model_dirs, tmp_path):
    from costmodel import load_model
    from costmodel.model.members import combine

    members = [load_model(model_dirs["scarab2"]) for _ in range(2)]   # equal members: σ is their floor
    folder = combine(members, seeds=[0, 1]).save(tmp_path / "ensemble")
    with live.client() as client:
        assert upload_model(client, "wb-ensemble", folder).status_code == 201
        map_id = client.post("/v1/maps", json=bump_map()).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "model": "wb-ensemble@1"}).json()
        sigma = npy(client.get(f"/v1/costmaps/{costmap['id']}?format=npy&layer=sigma"))
        geometric = client.post("/v1/costmaps", json={"map_id": map_id, "model": "builtin:geometric",
                                                      "robot": "spot"}).json()
        bin4 = npy(client.get(f"/v1/costmaps/{geometric['id']}?format=npy&heading=4"))
    page.driver.get(live.url("/"))  # a fresh page lists the new model (no refresh racing the selects)
    page.wait(lambda: page.js("return document.body.dataset.ready"), what="the page to load its lists")
    page.wait(lambda: page.js("return [...document.getElementById('view-scorer').options]"
                              ".some(o => o.value === 'model:wb-ensemble@1')"), what="the model in the list")
    show_costmap(page, map_id, "model:wb-ensemble@1")
    assert by_id(page, "view-layer-label").is_displayed() and not by_id(page, "view-heading-label").is_displayed()
    redraw(page, "view-layer", "sigma")
    assert by_id(page, "colourbar-label").text == "σ"
    assert readout_at(page, 32, 30) == pytest.approx(float(sigma[32, 30]), rel=1e-6)
    # builtin:geometric for Spot: heading bins, no σ
    assert show_costmap(page, map_id, "geometric:spot") == geometric["id"]
    assert by_id(page, "view-heading-label").is_displayed() and not by_id(page, "view-layer-label").is_displayed()
    assert page.js("return document.getElementById('view-heading').options.length") == geometric["headings"] + 1 == 17
    redraw(page, "view-heading", "4")
    assert readout_at(page, 32, 30) == pytest.approx(float(bin4[32, 30]), rel=1e-6)
    assert by_id(page, "colourbar-label").text == "cost"


def test_a_bad_map_file_shows_the_services_problem_detail(page, live, tmp_path):
    bad = tmp_path / "broken.png"
    bad.write_bytes(b"this is not a PNG")
    with live.client() as client:
        detail = client.post("/v1/maps", files={"file": ("broken.png", bad.read_bytes())}).json()["detail"]
    submit_files(page, "map-upload", [bad])
    note, shown = upload_outcome(page, "map-upload")
    assert note == ""
    assert shown == detail and "broken.png" in shown
    assert by_id(page, "map-error").get_attribute("role") == "alert"


def test_train_job_progress_is_live_and_its_card_shows_the_learning_curve(page, live, sim_run_files):
    epochs = 6
    tab(page, "datasets")
    submit_files(page, "run-upload", sim_run_files["spot"])
    assert upload_outcome(page, "run-upload") == ("stored 2 runs: spot-0.h5, spot-1.h5", "")
    select(page, "job-kind", "train")
    select(page, "job-robot", "spot")
    # the two runs' selects (job-ds-0, job-ds-1) once the page's lists have the upload
    page.wait(lambda: len(page.driver.find_elements("css selector", "#job-datasets select")) == 2,
              what="a select for each of the 2 uploaded runs")
    select(page, "job-ds-1", "val")
    epochs_input = by_id(page, "job-epochs")
    epochs_input.clear()
    epochs_input.send_keys(str(epochs))
    by_id(page, "job-name").send_keys("spot-ui")
    # Every state the job's view goes through, recorded by the page itself (a MutationObserver
    # runs after each event's handler): (epoch on the progress bar, points of the training
    # curve), read together; however slowly this test polls, no state is missed.
    page.js("""window.jobStates = [];
        new MutationObserver(() => {
          const epoch = document.getElementById('job-progress').dataset.epoch;
          const count = document.querySelector('#job-chart-loss polyline')?.dataset.count;
          if (epoch) window.jobStates.push([Number(epoch), Number(count ?? 0)]);
        }).observe(document.getElementById('job-watch'), {subtree: true, attributes: true, childList: true});""")
    by_id(page, "job-form").find_element("css selector", "button[type=submit]").click()
    ended = page.wait(lambda: page.js("return document.getElementById('job-state').dataset.state"), timeout_s=300,
                      what="the job to end")
    assert ended == "succeeded", by_id(page, "job-state").text
    seen = {tuple(pair) for pair in page.js("return window.jobStates")}
    epochs_seen = sorted({epoch for epoch, _ in seen})
    assert len(epochs_seen) >= 2 and epochs_seen[-1] == epochs, f"progress seen at epochs {epochs_seen}"
    assert all(count == epoch for epoch, count in seen), f"the curve has one point per epoch so far: {sorted(seen)}"
    assert "spot-ui@1" in by_id(page, "job-state").text
    page.js("document.getElementById('job-h').scrollIntoView()")
    page.save(FIGURES, "workbench_job.png")

    tab(page, "models")
    page.wait(lambda: page.driver.find_elements("css selector", 'button[data-ref="spot-ui@1"]'), what="the new model")
    page.driver.find_element("css selector", 'button[data-ref="spot-ui@1"]').click()
    page.wait(lambda: "spot-ui@1" in by_id(page, "model-detail").text, what="the model card")
    detail = by_id(page, "model-detail")
    assert "Trained directly" in detail.text and "angle" in detail.text
    curve = page.js("return [...document.querySelectorAll('#model-detail polyline')].map(p => [p.dataset.series, p.dataset.count])")
    assert ["train", str(epochs)] in curve and ["validation", str(epochs)] in curve
    page.js("document.getElementById('model-detail').scrollIntoView()")
    page.save(FIGURES, "workbench_model.png")


def test_a_transfer_job_can_be_cancelled_while_it_runs(page, live, sim_run_files):
    tab(page, "datasets")
    submit_files(page, "run-upload", sim_run_files["spot"])  # stored already when the train test ran: the same ids
    assert upload_outcome(page, "run-upload")[1] == ""
    select(page, "job-kind", "transfer")
    select(page, "job-robot", "spot")
    select(page, "job-teacher", "scarab2@1")
    select(page, "job-frozen", "4")
    epochs_input = by_id(page, "job-epochs")
    epochs_input.clear()
    epochs_input.send_keys("3000")
    by_id(page, "job-form").find_element("css selector", "button[type=submit]").click()
    page.wait(lambda: page.js("return document.getElementById('job-progress').dataset.epoch"), timeout_s=120,
              what="the transfer job's first epoch")
    assert page.js("return document.getElementById('job-progress').value") < 0.5
    by_id(page, "job-cancel").click()
    assert page.wait(lambda: page.js("return document.getElementById('job-state').dataset.state"), timeout_s=60,
                     what="the job to end") == "cancelled"


def test_keyboard_alone_sets_start_and_goal_and_every_control_is_labelled(page, live):
    from selenium.webdriver.common.keys import Keys

    with live.client() as client:
        map_id = client.post("/v1/maps", json=bump_map(48)).json()["id"]
    page.driver.find_element("id", "refresh").click()
    show_costmap(page, map_id, "robot:scarab2")
    viewport = by_id(page, "viewport")
    viewport.send_keys(Keys.ARROW_LEFT * 10 + Keys.ARROW_DOWN * 10 + Keys.ENTER)  # cursor starts at the centre
    viewport.send_keys(Keys.ARROW_RIGHT * 20 + Keys.ARROW_UP * 18 + Keys.ENTER)
    page.wait(lambda: page.js("return document.querySelectorAll('polyline.path').length") == 1, what="the path")
    assert page.js("return document.getElementById('start-x').value") == f"{(24 - 10 + 0.5) * 0.075:.4f}"
    assert page.js("return document.getElementById('goal-y').value") == f"{(24 - 10 + 18 + 0.5) * 0.075:.4f}"

    # typed coordinates and a keyboard-pressed Plan button
    by_id(page, "plan-clear").send_keys(Keys.ENTER)
    for field, value in (("start-x", "0.7"), ("start-y", "0.7"), ("goal-x", "2.9"), ("goal-y", "1.1")):
        by_id(page, field).send_keys(value)
    by_id(page, "plan-form").find_element("css selector", "button[type=submit]").send_keys(Keys.ENTER)
    page.wait(lambda: page.js("return document.querySelectorAll('polyline.path').length") == 1, what="the typed plan")

    unlabelled = page.js("""return [...document.querySelectorAll('input, select, button, [tabindex]')]
        .filter(e => !e.closest('[hidden]') && !(e.labels?.length || e.getAttribute('aria-label') || e.textContent.trim()))
        .map(e => e.outerHTML.slice(0, 80))""")
    assert unlabelled == []
    assert page.js("return [...document.querySelectorAll('button')].every(b => b.tabIndex >= 0)")


def test_zoom_and_pan_by_wheel_drag_keys_and_buttons(page, live):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin
    from selenium.webdriver.common.keys import Keys

    with live.client() as client:
        map_id = client.post("/v1/maps", json=bump_map(40)).json()["id"]
    page.driver.find_element("id", "refresh").click()
    show_costmap(page, map_id, "robot:scarab2")
    viewport = by_id(page, "viewport")
    fitted = canvas_box(page)
    ActionChains(page.driver).scroll_from_origin(ScrollOrigin.from_element(viewport), 0, -300).perform()
    page.wait(lambda: canvas_box(page)["width"] > fitted["width"] * 2, what="the wheel to zoom in")
    zoomed = canvas_box(page)
    ActionChains(page.driver).move_to_element(viewport).click_and_hold().move_by_offset(40, 0).move_by_offset(40, 0) \
        .release().perform()
    dragged = canvas_box(page)
    assert dragged["left"] == pytest.approx(zoomed["left"] + 80) and dragged["width"] == zoomed["width"]
    assert by_id(page, "start-x").get_attribute("value") == "", "a drag is not a click"
    viewport.send_keys(Keys.SHIFT + Keys.ARROW_RIGHT)
    assert canvas_box(page)["left"] == pytest.approx(dragged["left"] - 60)
    viewport.send_keys("0")
    assert canvas_box(page)["width"] == pytest.approx(fitted["width"])
    by_id(page, "zoom-in").click()
    assert canvas_box(page)["width"] == pytest.approx(fitted["width"] * 1.25)
    by_id(page, "zoom-fit").click()
    refitted = canvas_box(page)
    assert [refitted[k] for k in ("left", "top", "width")] == pytest.approx([fitted[k] for k in ("left", "top", "width")])


def test_an_already_computed_1024_costmap_is_drawn_within_a_second(page, live):
    rng = np.random.default_rng(3)
    elevation = (np.cumsum(np.cumsum(rng.normal(size=(1024, 1024)), 0), 1) * 1e-4).astype(np.float32)
    body = {"resolution": 0.075, "layers": {"elevation": {"dtype": "float32", "shape": [1024, 1024],
                                                           "base64": base64.b64encode(elevation.tobytes()).decode()}}}
    with live.client() as client:
        map_id = client.post("/v1/maps", json=body).json()["id"]
        costmap = client.post("/v1/costmaps", json={"map_id": map_id, "robot": "spot"}).json()
    page.driver.find_element("id", "refresh").click()
    tab(page, "costmaps")
    view = f'button[data-costmap="{costmap["id"]}"]'
    page.wait(lambda: page.driver.find_elements("css selector", view), what="the costmap in the list")
    page.driver.find_element("css selector", view).click()
    page.wait(lambda: page.js("return document.getElementById('costmap-canvas').dataset.drawn") == costmap["id"],
              timeout_s=30, what="the 1024² costmap")
    milliseconds = float(page.js("return document.getElementById('costmap-canvas').dataset.drawMs"))
    # The limit holds on an idle machine; where other processes keep the cores busy (a shared
    # CI machine, the suite's load test), the page gets its share of them: the limit scales by
    # the load per core over the last minute, never below 1 s.
    load = load_per_core()
    print(f"\n1024² costmap (with its elevation) drawn {milliseconds:.0f} ms after its request (load per core {load:.1f})")
    assert page.js("return [document.getElementById('costmap-canvas').width, document.getElementById('costmap-canvas').height]") == [1024, 1024]
    assert milliseconds < DRAW_LIMIT_MS * load


def test_phone_width_has_no_horizontal_overflow(page, live):
    with live.client() as client:
        map_id = client.post("/v1/maps", json=bump_map()).json()["id"]
    page.size(*PHONE)
    page.driver.get(live.url("/"))
    page.wait(lambda: page.js("return document.body.dataset.ready"), what="the page at phone width")
    show_costmap(page, map_id, "robot:spot")
    widths = page.js("return [document.documentElement.scrollWidth, document.documentElement.clientWidth, innerWidth]")
    assert widths[2] == PHONE[0] and widths[0] <= widths[1], f"scroll width {widths[0]} > client width {widths[1]}"
    assert page.js("return document.getElementById('viewport').getBoundingClientRect().width") <= PHONE[0]
    page.save(FIGURES, "workbench_phone.png")


# --- the token ------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def token_server(tmp_path_factory):
    server = Server(tmp_path_factory.mktemp("workbench-token") / "data", env={"TERREX_API_TOKEN": TOKEN}).start()
    yield server
    server.stop()


def has_session_route(server: Server) -> bool:
    """Whether POST /v1/session exists (the bearer header gets the request past a service's
    older write check, so a missing route answers 404 or 405 rather than 401)."""
    with server.client(TOKEN) as client:  # its timeout scaled by the load (httpx's own is 5 s)
        response = client.post("/v1/session", json={"token": TOKEN})
    return response.status_code not in (404, 405)


def enter_token(browser, token: str) -> None:
    browser.wait(lambda: browser.js("return document.getElementById('token-dialog').open"), what="the token dialog")
    field = by_id(browser, "token-input")
    field.clear()
    field.send_keys(token)
    by_id(browser, "token-form").find_element("css selector", "button[type=submit]").click()


def test_token_is_asked_once_and_exchanged_for_the_session_cookie(browser, token_server, tmp_path):
    if not has_session_route(token_server):
        pytest.skip("POST /v1/session answers 404/405: the hardening issue's session route is not in this branch "
                    "(the lead runs this test after merging it)")
    browser.size(*DESKTOP)
    browser.driver.delete_all_cookies()
    browser.driver.get(token_server.url("/"))
    enter_token(browser, "not-the-token")
    browser.wait(lambda: by_id(browser, "token-message").text not in ("", "This service needs a token."),
                 what="the wrong token's message")
    enter_token(browser, TOKEN)
    browser.wait(lambda: browser.js("return document.body.dataset.ready"), what="the page after signing in")
    assert by_id(browser, "session-status").text == "signed in"
    (cookie,) = [c for c in browser.driver.get_cookies() if c["name"] == "terrex_session"]
    assert cookie["httpOnly"] and cookie.get("sameSite") == "Strict"
    assert TOKEN not in browser.js("return document.cookie + JSON.stringify(localStorage) + JSON.stringify(sessionStorage)")
    map_file = tmp_path / "bump.json"
    map_file.write_text(json.dumps(bump_map(24)))
    submit_files(browser, "map-upload", [map_file])  # a write with the cookie and the CSRF header
    assert upload_outcome(browser, "map-upload")[1] == ""
    assert not browser.js("return document.getElementById('token-dialog').open"), "the token is asked for once"
    by_id(browser, "sign-out").click()
    browser.wait(lambda: by_id(browser, "session-status").text == "token needed", what="signing out")
    browser.script_errors()


def test_without_a_session_route_the_token_is_sent_as_a_bearer_header(browser, token_server, tmp_path):
    if has_session_route(token_server):
        pytest.skip("this service has the session route: the cookie path is tested instead")
    browser.size(*DESKTOP)
    browser.driver.get(token_server.url("/"))
    browser.wait(lambda: browser.js("return document.body.dataset.ready"), what="the page")
    map_file = tmp_path / "bump.json"
    map_file.write_text(json.dumps(bump_map(24)))
    submit_files(browser, "map-upload", [map_file])
    enter_token(browser, TOKEN)  # the write was refused (401): the page asks, then repeats it
    assert upload_outcome(browser, "map-upload")[1] == ""
    assert by_id(browser, "session-status").text == "signed in"
    with token_server.client(TOKEN) as client:
        assert len(client.get("/v1/maps").json()["maps"]) == 1
    browser.script_errors()


def test_p_stuck_is_drawn_and_the_plan_form_offers_the_failure_options(page, live):
    """A costmap with a p_stuck layer (stored as a traversability model would store it): the
    viewer draws P(stuck) like any layer, and a plan with a chance constraint keeps off the
    likely-stuck cheap row and states its probability of getting through."""
    from app.refs import BuiltinRef
    from app.store import Store
    from costmodel.core.terrain_map import TerrainMap
    from costmodel.model.costmaps import ScoredCostmap

    size = 48
    with live.client() as client:
        map_id = client.post("/v1/maps", json=bump_map(size)).json()["id"]
    costs = np.full((size, size), 2.0, dtype=np.float32)
    costs[24, :] = 1.0
    p_stuck = np.full((size, size), 0.02, dtype=np.float32)
    p_stuck[24, 2:-2] = 0.7
    layers = {"mean": costs, "p_stuck": p_stuck}
    store = Store(live.data_dir)
    flat = TerrainMap(layers={"elevation": np.zeros((size, size), dtype=np.float32)}, resolution=0.075)
    store.add_costmap(map_id, BuiltinRef("builtin:geometric", "spot"),
                      ScoredCostmap(grid=flat.geometry, shape=flat.shape, terrain=flat, headings=1, heading="min",
                                    layers=layers, least=layers, resampled_from=None, on_map_grid=True,
                                    model="builtin:geometric", robot="spot"), seconds=0.01)
    del store
    page.driver.get(live.url("/"))  # a fresh page lists the new map
    page.wait(lambda: page.js("return document.body.dataset.ready"), what="the page to load its lists")
    show_costmap(page, map_id, "geometric:spot")
    assert by_id(page, "view-layer-label").is_displayed() and by_id(page, "plan-p-max-label").is_displayed()
    redraw(page, "view-layer", "p_stuck")
    assert by_id(page, "colourbar-label").text == "P(stuck)"
    assert readout_at(page, 24, 20) == pytest.approx(0.7, rel=1e-6)
    start, goal = (24.5 * 0.075, 0.5 * 0.075), (24.5 * 0.075, 47.5 * 0.075)   # (y, x): row 24's first and last cells
    for which, (x, y) in (("start", (start[1], start[0])), ("goal", (goal[1], goal[0]))):
        page.js(f"document.getElementById('{which}-x').value = arguments[0];"
                f"document.getElementById('{which}-y').value = arguments[1]", x, y)
    page.js("document.getElementById('plan-p-max').value = '0.5'")
    by_id(page, "plan-form").find_element("css selector", "button[type=submit]").click()
    page.wait(lambda: page.js("return document.querySelectorAll('polyline.path').length") == 1
              or by_id(page, "plan-error").text, what="the path")
    assert by_id(page, "plan-error").text == ""
    with live.client() as client:
        expected = client.post("/v1/plans", json={"map_id": map_id, "model": "builtin:geometric", "robot": "spot",
                                                  "start": {"x": start[1], "y": start[0]},
                                                  "goal": {"x": goal[1], "y": goal[0]}, "p_max": 0.5}).json()
    assert expected["found"] and not any(p_stuck[r, c] > 0.5 for r, c in expected["cells"])
    shown = float(page.js("return document.querySelector('polyline.path').dataset.cost"))
    assert shown == pytest.approx(expected["cost"])
    assert f"P(through) {expected['p_through']:.3f}" in by_id(page, "plan-results").text
