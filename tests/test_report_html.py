"""The HTML report in a real browser: Debian's headless Chromium, driven over the DevTools
protocol on a pipe (support/chromium.py).  At 400 and 1200 CSS pixels wide: no console error, no
network request, no horizontal scroll (the layout's content width against the viewport's, from
Page.getLayoutMetrics and the root element's scrollWidth, and no element past the right edge
outside a formula's own scrolling box), MathML laid out as MathML for every formula, the text
holds ρ, n0, p0 and the bound, the screenshot is not blank, and the page prints (A4 PDF).
Skipped, with the reason, where chromium is not installed (`make tools` installs it)."""
import io
import re

import pytest

import dobc_sym
from support.chromium import Browser, binary
from conftest import EXAMPLES
from dobc_sym.reporting import document

pytestmark = pytest.mark.skipif(binary() is None, reason="chromium is not installed (make tools "
                                "installs Debian's chromium where it can)")


@pytest.fixture(scope="module")
def duffing():
    return dobc_sym.derive(dobc_sym.load_model(EXAMPLES / "duffing.toml"))


@pytest.fixture(scope="module")
def page(tmp_path_factory, duffing):
    path = tmp_path_factory.mktemp("html") / "duffing.html"
    dobc_sym.report(duffing, path)
    return path


@pytest.fixture(scope="module")
def browser():
    with Browser() as b:
        yield b


@pytest.fixture(scope="module", params=[400, 1200], ids=lambda w: f"{w}px")
def shown(request, browser, page):
    return request.param, browser.open(page.as_uri(), request.param)


def test_no_console_errors_no_network_no_script(shown):
    _, s = shown
    assert s["console"] == [] and s["requests"] == [] and s["scripts"] == 0


def test_no_horizontal_scroll(shown):
    width, s = shown
    layout = s["layout"]
    assert layout["cssLayoutViewport"]["clientWidth"] == width == s["clientWidth"]
    assert layout["cssContentSize"]["width"] <= width and s["scrollWidth"] <= width
    assert s["wider"] == []          # long formulas scroll inside their own box


def test_a_mathml_element_for_each_quantity(shown, duffing):
    _, s = shown
    doc = document.build(duffing, version=dobc_sym.__version__)
    formulas = {i.key for sec in doc.sections for i in sec.items if i.expr is not None}
    assert s["math"] == len(formulas) and s["mathDisplay"] == ["block math"]  # laid out as MathML
    has_math = dict(s["keys"])
    for key in ("relative_degree", "output_derivative", "n", "n0", "p0", "p", "l", "z_dot",
                "w_hat", "g0", "beta", "alpha", "control", "estimation_error_bound"):
        assert has_math[key], key


def test_the_text_names_the_design(shown):
    _, s = shown
    text = s["text"]
    for words in ("relative degree ρ from w to h", "n0 = min |n(x)|", "p0, the observer gain",
                  "bound on |w − ŵ|", "= 0.8, with the disturbance rate wd = 4",
                  "largest dt, forward Euler"):
        assert words in text, words


def test_the_screenshot_is_not_blank(shown):
    from PIL import Image
    width, s = shown
    image = Image.open(io.BytesIO(s["png"])).convert("RGB")
    assert image.size == (width, 900)
    colours = image.getcolors(maxcolors=1 << 20)
    white = max(colours)[0]            # the background, the most frequent colour
    assert len(colours) > 50 and white < 0.97 * width * 900
    # the right edge: nothing cut off there (a margin of background)
    edge = image.crop((width - 4, 0, width, 900)).getcolors()
    assert len(edge) == 1


def test_the_page_prints(shown):
    _, s = shown
    pdf = s["pdf"]
    pages = re.findall(rb"/Type\s*/Page\b(?!s)", pdf)
    count = re.search(rb"/Type\s*/Pages\b.*?/Count (\d+)", pdf, flags=re.S) or \
        re.search(rb"/Count (\d+)", pdf)
    assert pdf[:5] == b"%PDF-" and 3 <= len(pages) == int(count.group(1)) <= 12
