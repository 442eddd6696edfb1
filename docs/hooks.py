"""MkDocs hooks of the nrm site (mkdocs.yml: ``hooks``).

When the site is built:

* ``nrm demo`` runs in a fresh process and its figures become
  ``figures/fig3_mvc.png``, ``fig4_inversion.png``, ``fig6_relation.png``;
* each FMU's reference result (``fmu_src/<model>/documentation/reference.csv``)
  is drawn as ``figures/<FMU>-reference.svg`` by the function that draws the
  figure inside the FMU's own ``documentation/index.html``;
* ``nrm paper``'s output replaces ``<!-- nrm-paper -->`` on the model page;
* the equations (arithmatex's generic output of ``$$`` blocks) become
  MathML, as in the FMUs' pages: no script, nothing loaded from the network.

Nothing is written into the source tree; the results are kept for the
life of the process, so ``mkdocs serve`` runs the demo once.
"""

import html
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parent.parent
DEMO_FIGURES = ("fig3_mvc.png", "fig4_inversion.png", "fig6_relation.png")
PAPER_MARK = "<!-- nrm-paper -->"
BLOCK_MATH = re.compile(r'<div class="arithmatex">\s*\\\[(.*?)\\\]\s*</div>', re.S)
INLINE_MATH = re.compile(r'<span class="arithmatex">\\\((.*?)\\\)</span>', re.S)

_made = {}


def _run_nrm(*args):
    """stdout of the ``nrm`` command line with ``args``, in a fresh process."""
    env = dict(os.environ, MPLBACKEND="Agg")
    code = "import sys; from nrm.frontends.cli import main; sys.exit(main(sys.argv[1:]))"
    run = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env,
                         capture_output=True, text=True)
    if run.returncode != 0:
        raise RuntimeError(f"nrm {' '.join(args)} failed:\n{run.stdout}{run.stderr}")
    return run.stdout


def _generated():
    """``{site path: bytes}`` of the generated figures, and the paper text."""
    if _made:
        return _made
    from nrm.fmi import docpage

    with tempfile.TemporaryDirectory(prefix="nrm_docs_") as tmp:
        out = Path(tmp) / "demo"
        _run_nrm("demo", "--out", str(out))
        files = {f"figures/{name}": (out / name).read_bytes() for name in DEMO_FIGURES}
    for name, folder in (("LumbarExtensor", "lumbar_extensor"),
                         ("TrainerDevice", "trainer_device"),
                         ("ActivationController", "activation_controller")):
        columns, ylabel, _ = docpage.FIGURES[name]
        text = (ROOT / "fmu_src" / folder / "documentation" / "reference.csv").read_text()
        files[f"figures/{name}-reference.svg"] = docpage.reference_figure_svg(
            text, columns, ylabel).encode()
    _made["files"] = files
    _made["paper"] = _run_nrm("paper")
    return _made


def on_files(files, config):
    for path, content in _generated()["files"].items():
        files.append(File.generated(config, path, content=content))
    return files


def on_page_markdown(markdown, page, config, files):
    if PAPER_MARK in markdown:
        markdown = markdown.replace(PAPER_MARK, "```text\n" + _generated()["paper"].rstrip()
                                    + "\n```")
    return markdown


def on_page_content(content, page, config, files):
    from nrm.fmi.docpage import latex_to_mathml

    content = BLOCK_MATH.sub(
        lambda m: '<div class="math">' + latex_to_mathml(html.unescape(m.group(1))) + "</div>",
        content)
    return INLINE_MATH.sub(
        lambda m: latex_to_mathml(html.unescape(m.group(1)), display=False), content)
