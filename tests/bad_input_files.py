"""The input files of the bad-input table (tests/test_bad_inputs.py): the
recordings, parameter files, packages and cohort files a user may give by
mistake or on purpose -- damaged, hostile (an entity bomb, an external
entity, a zip bomb), of the wrong kind or encoding -- made afresh in a
folder for every test module that runs the table. The table's rows name
them by file name under ``{in}``."""

import os
import zipfile
from pathlib import Path

import numpy as np

BOMB = (b'<?xml version="1.0"?>\n<!DOCTYPE lolz [\n <!ENTITY lol "lol">\n'
        + b"".join(f' <!ENTITY lol{i} "{("&lol" + (str(i - 1) if i > 1 else "") + ";") * 10}">\n'
                   .encode() for i in range(1, 10))
        + b']>\n<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
          b'SystemStructureDescription" version="1.0" name="&lol9;"/>\n')
XXE = (b'<?xml version="1.0"?>\n<!DOCTYPE a [<!ENTITY x SYSTEM "file://SECRET">]>\n'
       b'<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
       b'SystemStructureDescription" version="1.0" name="&x;"/>\n')


def _zip(path, entries):
    with zipfile.ZipFile(path, "w") as z:
        for name, data in entries.items():
            z.writestr(name, data)


def _zip_bomb(megabytes):
    """A zip of one entry of ``megabytes`` MiB of zeros (a few hundred kB)."""
    import io
    buffer = io.BytesIO()
    chunk = bytes(2 ** 20)
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as z:
        with z.open("SystemStructure.ssd", "w") as f:
            for _ in range(megabytes):
                f.write(chunk)
    return buffer.getvalue()


def _fmu_with_entity(fmu, secret):
    """The FMU ``fmu`` (bytes) whose modelDescription.xml declares an
    external entity on the file ``secret`` and uses it in an attribute."""
    import io
    with zipfile.ZipFile(io.BytesIO(fmu)) as z:
        files = {n: z.read(n) for n in z.namelist()}
    md = files["modelDescription.xml"].decode()
    head, rest = md.split("?>", 1)
    rest = rest.replace("<fmiModelDescription", '<fmiModelDescription author="&x;"', 1)
    files["modelDescription.xml"] = (head + "?>\n<!DOCTYPE fmiModelDescription [<!ENTITY x "
                                     f'SYSTEM "file://{secret}">]>' + rest).encode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        for name, data in files.items():
            z.writestr(name, data)
    return buffer.getvalue()


def make_inputs(folder, package):
    """Write the hostile and the good input files into ``folder``;
    ``package`` is a real LumbarInverse.ssp."""
    from nrm.formulas.analytic import mvc_moment
    folder = Path(folder)
    t = np.arange(1, 2001) / 100.0
    good = "time_s,moment_Nm\n" + "".join(
        f"{float(a)!r},{float(b)!r}\n" for a, b in zip(t, mvc_moment(t, 119.82, 0.11, 0.58, 6.99)))
    body = "".join(f"{0.01 * (i + 1)!r},50.0\n" for i in range(20))
    files = {
        "good.csv": good, "rec.png": good, "rec.ssv": good,
        "empty.csv": b"", "header-only.csv": "time_s,moment_Nm\n",
        "garbage.csv": bytes(range(256)) * 16,
        "latin1.csv": b"time_s,moment_Nm\n" + body.encode() + b"0.3,1\xe9\n",
        "long-line.csv": "time_s,moment_Nm\n" + "1" * 2_000_000 + ",2\n",
        "nan.csv": "time_s,moment_Nm\n" + body + "0.3,nan\n",
        "inf.csv": "time_s,moment_Nm\n" + body + "0.3,inf\n",
        "text.csv": "time_s,moment_Nm\n" + body + "0.3,abc\n",
        "one-column.csv": "time_s,moment_Nm\n" + "".join(f"{0.01 * (i + 1)!r}\n"
                                                        for i in range(20)),
        "few.csv": "time_s,moment_Nm\n0.01,1\n0.02,2\n0.03,3\n",
        "unsorted.csv": "time_s,moment_Nm\n" + body + "0.1,50\n",
        "wrong-header.csv": "time,force\n" + body,
        "zeros.csv": "time_s,moment_Nm\n" + "".join(f"{0.01 * (i + 1)!r},0\n" for i in range(20)),
        "old.xls": b"\xd0\xcf\x11\xe0\xa1\xb1\x1a\xe1" + bytes(504),
        "overflow.csv": "time_s,moment_Nm\n" + body[:body.index("0.11")] + "0.105,1e301\n"
        + body[body.index("0.11"):],
        "not-zip.ssp": "hello", "empty.ssp": b"",
        "truncated.ssp": Path(package).read_bytes()[:Path(package).stat().st_size // 2],
        "pkg.ssp": Path(package).read_bytes(),
    }
    for name, data in files.items():
        (folder / name).write_bytes(data.encode() if isinstance(data, str) else data)
    (folder / "folder.png").mkdir()
    os.mkfifo(folder / "pipe.csv")
    secret = folder / "secret.txt"
    secret.write_text("SECRET-CONTENT")
    xxe = XXE.replace(b"SECRET", str(secret).encode())
    ssd = b'<?xml version="1.0" encoding="UTF-8"?>\n'
    _zip(folder / "no-ssd.ssp", {"readme.txt": "no system"})
    _zip(folder / "not-xml.ssp", {"SystemStructure.ssd": b"<not xml"})
    _zip(folder / "wrong-root.ssp", {"SystemStructure.ssd": ssd + b"<foo/>"})
    _zip(folder / "schema.ssp", {"SystemStructure.ssd": ssd + (
        b'<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/'
        b'SystemStructureDescription" version="1.0" name="x"><ssd:Nonsense/>'
        b'</ssd:SystemStructureDescription>')})
    _zip(folder / "bomb.ssp", {"SystemStructure.ssd": BOMB})
    _zip(folder / "xxe.ssp", {"SystemStructure.ssd": xxe})
    with zipfile.ZipFile(package) as z:
        person2 = z.read("resources/person2.ssv").decode()
        outer = {n: z.read(n) for n in z.namelist()}
    bomb = _zip_bomb(300)
    (folder / "zip-bomb.ssp").write_bytes(bomb)
    _zip(folder / "fmu-bomb.ssp", {**outer, "resources/LumbarExtensor.fmu": bomb})
    _zip(folder / "fmu-xxe.ssp", {**outer, "resources/LumbarExtensor.fmu":
                                  _fmu_with_entity(outer["resources/LumbarExtensor.fmu"],
                                                   secret)})
    (folder / "person2.ssv").write_text(person2)
    first = person2.index('<ssv:Real value="') + len('<ssv:Real value="')
    value_end = person2.index('"', first)
    for name, value in (("nan", "NaN"), ("huge", "1e309"), ("word", "heavy")):
        (folder / f"{name}.ssv").write_text(person2[:first] + value + person2[value_end:])
    pset = (b'<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/'
            b'SystemStructureParameterValues" version="1.0" name="&lol9;"/>')
    bomb_ssv = BOMB.split(b"]>")[0] + b"]>\n" + pset + b"\n"
    (folder / "bomb.ssv").write_bytes(bomb_ssv)
    (folder / "bomb-utf16.ssv").write_bytes(
        bomb_ssv.replace(b'<?xml version="1.0"?>', b'<?xml version="1.0" encoding="UTF-16"?>')
        .decode().encode("utf-16"))
    (folder / "xxe.ssv").write_bytes(xxe.split(b"]>")[0] + b"]>\n" + pset.replace(
        b"&lol9;", b"&x;") + b"\n")
    return folder


def make_batch_inputs(folder):
    """The good and the hostile cohort files of the batch rows, in ``folder``."""
    header = "id,M_max,T_fat,fit_min,shoulder_height,body_mass\n"
    person2 = "p2,119.82,6.99,0.58,0.68,60\n"
    files = {
        "cohort.csv": header + person2,
        "cohort-header-only.csv": header,
        "cohort-semicolon.csv": (header + person2).replace(",", ";"),
        "cohort.xlsx": b"PK\x03\x04" + bytes(60),
        "cohort-missing-column.csv": "id,M_max,T_fat,fit_min,shoulder_height\n"
                                     "p2,119.82,6.99,0.58,0.68\n",
        "cohort-unknown-column.csv": header.replace("\n", ",colour\n") + person2.replace(
            "\n", ",red\n"),
        "cohort-repeated-column.csv": header.replace("\n", ",M_max\n") + person2.replace(
            "\n", ",120\n"),
        "cohort-latin1.csv": header.encode() + b"p\xe9," + person2[3:].encode(),
        "cohort-huge-field.csv": header + "p2," + "1" * 2_000_000 + ",6.99,0.58,0.68,60\n",
    }
    for name, data in files.items():
        (Path(folder) / name).write_bytes(data.encode() if isinstance(data, str) else data)
