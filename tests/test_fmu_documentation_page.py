"""Each FMU's documentation/index.html is a rendered, self-contained page.

Built from the FMU's README (nrm/fmi/docpage.py): the equations as MathML
(not LaTeX or preformatted text), the reference result as an inline SVG
whose curves are the data of documentation/reference.csv, and nothing
loaded from elsewhere (every src/href is a fragment inside the page).
"""

import csv
import io
import re
import zipfile

import pytest

#: Per FMU: equation numbers its README's equations must show.
EQUATIONS = {"lumbar": ("(9)", "(10)", "(12)", "(16)", "(18)"),
             "trainer": (),
             "controller": ("(15)", "(6)")}
#: Per FMU: the curves of its figure (lumbar: a_req, a_peak, fit; trainer:
#: M_load; controller: a, a_ff, fit_est).
CURVES = {"lumbar": 3, "trainer": 1, "controller": 3}


@pytest.fixture(params=list(EQUATIONS))
def shipped(request, fmu_path, trainer_path, controller_path):
    fmu = {"lumbar": fmu_path, "trainer": trainer_path, "controller": controller_path}
    with zipfile.ZipFile(fmu[request.param]) as z:
        return (request.param, z.read("documentation/index.html").decode(),
                z.read("documentation/reference.csv").decode())


def test_equations_are_mathml(shipped):
    which, page, _ = shipped
    maths = re.findall(r"<math\b.*?</math>", page, re.S)
    assert maths, "no MathML in index.html"
    assert "$$" not in page and "\\frac" not in page and "\\text" not in page
    text = re.sub(r"<[^>]+>", "", "".join(maths))
    for number in EQUATIONS[which]:
        assert number.strip("()") in text, number
    assert "<h2" in page and "## " not in page.split("<body>")[1]


def test_figure_is_inline_svg_of_the_reference_result(shipped):
    which, page, reference = shipped
    svgs = re.findall(r"<svg\b.*?</svg>", page, re.S)
    assert len(svgs) == 1
    rows = list(csv.DictReader(io.StringIO(reference)))
    # One unsimplified path per curve: a vertex per row of the CSV.
    curves = [p for p in re.findall(r'<path d="M ([^"]*)"', svgs[0])
              if len(re.findall(r"\bL ", p)) + 1 == len(rows)]
    assert len(curves) == CURVES[which]


def test_page_loads_nothing_from_elsewhere(shipped):
    _, page, _ = shipped
    links = re.findall(r'\b(?:src|href)\s*=\s*"([^"]*)"', page)
    assert all(link.startswith("#") for link in links), links
    assert "<script" not in page and "<link" not in page and "@import" not in page
