"""The FMU's ``documentation/index.html``: its README rendered, self-contained.

The page is made at build time from the FMU's
``fmu_src/<model>/documentation/README.md`` (Markdown, with its equations
as ``$$ … $$`` blocks of LaTeX) and ``reference.csv`` (the independently
computed reference result), the same sources the project's documentation
site includes. Equations become MathML (latex2mathml), which browsers render
without scripts; the figure of the reference result is an SVG drawn by
matplotlib and placed inline. The page loads nothing from the network.

The output is deterministic: the SVG carries no date and a fixed id salt,
so two builds with the same Markdown, latex2mathml and matplotlib give the
same bytes.
"""

import csv
import html
import io
import re

#: ``$$`` on a line of its own, the LaTeX, ``$$`` on a line of its own.
DISPLAY_MATH = re.compile(r"^\$\$[ \t]*\n(.*?)\n\$\$[ \t]*$", re.S | re.M)
PLACEHOLDER = "NRMDISPLAYMATH{}"

#: Per FMU: the reference result's columns to plot, the y label, and what
#: the figure shows.
FIGURES = {
    "LumbarExtensor": (("a_req", "a_peak", "fit"), "[1]",
                       "Mode 3 with the defaults (person 2, Table 2) at m = 39.5 kg: the "
                       "required activation a_req, its running peak a_peak and the "
                       "fitness fit; a_req first reaches 1 once fatigue has lowered fit."),
    "TrainerDevice": (("M_load",), "M_load [N.m]",
                      "A 47 kg stack on a cam with Coulomb and viscous friction, the "
                      "stack's inertia on and a lever inertia, driven by the paper's "
                      "exercise motion over two repetitions: the load moment M_load on "
                      "the trunk, 0 while the stack rests below phi_rest (slack cable)."),
    "ActivationController": (("a", "a_ff", "fit_est"), "[1]",
                             "Person 2 at the paper's load moment for 39.5 kg, feed-forward "
                             "only: the activation a (= a_ff) and the controller's fitness "
                             "estimate fit_est; a_ff reaches 1 and the set ends by "
                             "saturation, then a = 0."),
}

STYLE = """body{font-family:sans-serif;max-width:70em;margin:auto;padding:0 1em;line-height:1.4}
td,th{border:1px solid #999;padding:2px 6px;vertical-align:top}
table{border-collapse:collapse}
pre{background:#f4f4f4;padding:.5em;overflow-x:auto}
code{background:#f4f4f4}
div.math{overflow-x:auto;margin:1em 0}
figure{margin:1em 0}
figcaption{font-size:90%;color:#333}"""


def latex_to_mathml(tex, display=True):
    """MathML for the LaTeX ``tex`` (a ``<math>`` element)."""
    from latex2mathml.converter import convert
    return convert(tex.strip(), display="block" if display else "inline")


def render_markdown(text):
    """HTML of the Markdown ``text``, its ``$$`` blocks as MathML."""
    import markdown

    maths = []

    def stash(match):
        maths.append(latex_to_mathml(match.group(1)))
        return "\n" + PLACEHOLDER.format(len(maths) - 1) + "\n"

    body = markdown.markdown(DISPLAY_MATH.sub(stash, text),
                             extensions=["tables", "fenced_code", "sane_lists"])
    for i, mathml in enumerate(maths):
        body = body.replace(f"<p>{PLACEHOLDER.format(i)}</p>",
                            f'<div class="math">{mathml}</div>')
    return body


def reference_figure_svg(csv_text, columns, ylabel):
    """An SVG (text) plotting ``columns`` of a reference CSV over its time."""
    from matplotlib import rc_context
    from matplotlib.backends.backend_svg import FigureCanvasSVG
    from matplotlib.figure import Figure

    rows = list(csv.DictReader(io.StringIO(csv_text)))
    time = [float(r["time"]) for r in rows]
    with rc_context({"svg.hashsalt": "nrm", "svg.fonttype": "none", "path.simplify": False,
                     "font.family": "sans-serif", "font.size": 10}):
        fig = Figure(figsize=(7.0, 3.2))
        FigureCanvasSVG(fig)
        ax = fig.add_subplot()
        for name in columns:
            ax.plot(time, [float(r[name]) for r in rows], label=name)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        fig.tight_layout()
        out = io.StringIO()
        fig.savefig(out, format="svg", metadata={"Date": None})
    svg = out.getvalue()
    svg = re.sub(r"\s*<metadata>.*?</metadata>", "", svg, flags=re.S)
    return svg[svg.index("<svg"):]


def variable_rows(variables):
    """The variable table's ``<tr>`` lines (one per variable, on one line)."""
    rows = []
    for v in variables:
        settable = v.kind in ("parameter", "input")
        rng = v.allowed() if settable else ""
        unit = "" if v.type != "Real" else v.unit
        default = v.default if settable else ""
        if v.type == "Boolean" and settable:
            default = "true" if v.default else "false"
        rows.append("<tr>" + "".join(f"<td>{html.escape(str(x))}</td>" for x in (
            v.name, v.kind, v.type, unit, default, rng, v.description)) + "</tr>")
    return rows


def page(name, readme, variables, reference_csv=None):
    """The whole ``index.html`` of FMU ``name`` (text)."""
    figure = ""
    if reference_csv is not None and name in FIGURES:
        columns, ylabel, caption = FIGURES[name]
        figure = (f"<h2>Figure: the reference result</h2>\n<figure>\n"
                  f"{reference_figure_svg(reference_csv, columns, ylabel)}"
                  f"<figcaption>{html.escape(caption)} Data: documentation/reference.csv."
                  f"</figcaption>\n</figure>\n")
    rows = "\n".join(variable_rows(variables))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(name)} FMU</title>
<style>{STYLE}</style></head><body>
{render_markdown(readme)}
{figure}<h2>Variables</h2>
<table><tr><th>name</th><th>causality</th><th>type</th><th>unit</th>
<th>default</th><th>allowed</th><th>description</th></tr>
{rows}
</table></body></html>
"""
