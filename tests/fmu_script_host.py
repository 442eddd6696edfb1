"""The scripted C host (``c_host/fmu_script.c``): build it for linux64 and
win64, run a script through it (natively, under wine or valgrind), parse
its output and compare two outputs.

The host prints ``CALL <command>``, then the messages the FMU logged during
that call (``LOG status=S category=C instance=I: text``), then the result
(``-> <status> name=value ...``; ``STEP t=T -> ...`` lines for ``run``).
Reals are printed with %.17g, so equal text is equal bits.
"""

import contextlib
import os
import re
import shutil
import subprocess
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import fmpy

HERE = Path(__file__).parent
SOURCES = [str(HERE / "c_host" / f) for f in ("fmu_script.c", "fmu_script_base.c")]
HEADERS = Path(fmpy.__file__).parent / "c-code"
MINGW = "x86_64-w64-mingw32-gcc"
WINE = "/usr/lib/wine/wine64"
WINESERVER = "/usr/lib/wine/wineserver64"
#: The bound for linux64 against win64: |a - b| <= TOLERANCE * max(1, |a|, |b|).
TOLERANCE = 1e-12


def build_linux_host(folder):
    """The host for linux64, or None without a C compiler."""
    cc = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if cc is None:
        return None
    exe = Path(folder) / "fmu_script"
    subprocess.run([cc, "-std=c99", "-O1", "-g", "-Wall", "-Wextra", "-Werror", f"-I{HEADERS}",
                    *SOURCES, "-o", str(exe), "-ldl", "-pthread", "-lm"], check=True)
    return exe


def build_windows_host(folder):
    """The host for win64 (statically linked: it needs only KERNEL32 and
    msvcrt), or None without mingw."""
    cc = shutil.which(MINGW)
    if cc is None:
        return None
    exe = Path(folder) / "fmu_script.exe"
    subprocess.run([cc, "-std=c99", "-O1", "-Wall", "-Wextra", "-Werror",
                    "-D__USE_MINGW_ANSI_STDIO=1", f"-I{HEADERS}", *SOURCES, "-o", str(exe),
                    "-static"], check=True)
    return exe


def extract(fmu, folder):
    """The FMU unzipped into ``folder``."""
    folder = Path(folder)
    with zipfile.ZipFile(fmu) as z:
        z.extractall(folder)
    return folder


def windows_path(path):
    """The path as a Windows program under wine sees it (drive Z: is /)."""
    return "Z:" + str(Path(path).resolve()).replace("/", "\\")


class Wine:
    """One wine prefix for a test session (its first start initialises it)."""

    def __init__(self, prefix):
        self.prefix = Path(prefix)
        self.env = dict(os.environ, WINEPREFIX=str(self.prefix), WINEDEBUG="-all",
                        WINEDLLOVERRIDES="mscoree,mshtml=")

    def run(self, exe, *args, timeout=900):
        return subprocess.run([WINE, str(exe), *args], capture_output=True, text=True,
                              env=self.env, timeout=timeout)

    @contextlib.contextmanager
    def server_kept_up(self):
        """Keep the prefix's wineserver and its services running while in
        the block, by one idle wine process (``cmd.exe`` waiting on its
        input). Without a client the server ends 3 s after the last
        process, and every wine start after that starts it again with
        wineboot, services, explorer and plugplay (most of a short run's
        time). The idle process ends when its input closes; the server then
        ends by itself, as before, also when other test processes use the
        prefix."""
        keeper = subprocess.Popen([WINE, "cmd.exe"], stdin=subprocess.PIPE,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                  env=self.env)
        try:
            yield self
        finally:
            keeper.stdin.close()
            try:
                keeper.wait(timeout=60)
            except subprocess.TimeoutExpired:
                keeper.kill()
                keeper.wait()

    def close(self):
        if Path(WINESERVER).exists():
            subprocess.run([WINESERVER, "-k"], env=self.env, capture_output=True, timeout=60)


def run_script(host, fmu_dir, model, script, tmp_path, wine=None, wrapper=(), timeout=900,
               name="script", env=None):
    """Run ``script`` (text) in ``host`` on the extracted FMU (``env``: more
    environment variables); (exit code, output)."""
    path = Path(tmp_path) / f"{name}.txt"
    path.write_text(script)
    if wine is not None:
        run = wine.run(host, windows_path(fmu_dir), model, windows_path(path), timeout=timeout)
    else:
        run = subprocess.run([*wrapper, str(host), str(fmu_dir), model, str(path)],
                             capture_output=True, text=True, timeout=timeout,
                             env=dict(os.environ, **(env or {})))
    return run.returncode, run.stdout.replace("\r\n", "\n") + run.stderr.replace("\r\n", "\n")


@dataclass
class Call:
    command: str
    logs: list = field(default_factory=list)
    result: str = ""
    steps: list = field(default_factory=list)

    @property
    def status(self):
        """The call's fmi2Status (None for a result that is not a number)."""
        word = self.result.split(" ", 1)[0]
        return int(word) if word.lstrip("-").isdigit() else None


def parse(out):
    """The host's output as a list of Call."""
    calls = []
    for line in out.splitlines():
        if line.startswith("CALL "):
            calls.append(Call(line[5:]))
        elif not calls:
            continue
        elif line.startswith("LOG "):
            calls[-1].logs.append(line)
        elif line.startswith("-> "):
            calls[-1].result = line[3:]
        elif line.startswith("STEP "):
            calls[-1].steps.append(line)
    return calls


NUMBER = re.compile(r"(?<![\w.])(-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)(?![\w.])")


PROTOCOL = ("CALL ", "LOG ", "-> ", "STEP ", "END ", "THREAD ")


def protocol_lines(out):
    """The host's own lines of an output (not what the loader, wine or
    valgrind may add on stderr)."""
    return [line for line in out.splitlines() if line.startswith(PROTOCOL)]


def compare(reference, other, tolerance=TOLERANCE):
    """(worst scaled difference, list of mismatches) of two outputs: the
    same lines, the logged messages character for character, the same text
    around the numbers elsewhere, and every number within ``tolerance``
    (scaled by max(1, |a|, |b|)) of the other's."""
    a_lines, b_lines = protocol_lines(reference), protocol_lines(other)
    mismatches, worst = [], 0.0
    if len(a_lines) != len(b_lines):
        first = next((i for i, (a, b) in enumerate(zip(a_lines, b_lines)) if a != b),
                     min(len(a_lines), len(b_lines)))
        mismatches.append(f"{len(a_lines)} lines against {len(b_lines)}, from line {first}:\n"
                          + "\n".join(a_lines[first:first + 3]) + "\n--- against:\n"
                          + "\n".join(b_lines[first:first + 3]))
    for a, b in zip(a_lines, b_lines):
        if a.startswith("LOG ") or b.startswith("LOG "):
            if a != b:
                mismatches.append(f"message differs:\n  {a}\n  {b}")
            continue
        a_parts, b_parts = NUMBER.split(a), NUMBER.split(b)
        if len(a_parts) != len(b_parts) or a_parts[::2] != b_parts[::2]:
            mismatches.append(f"text differs:\n  {a}\n  {b}")
            continue
        for x, y in zip(a_parts[1::2], b_parts[1::2]):
            fx, fy = float(x), float(y)
            scaled = abs(fx - fy) / max(1.0, abs(fx), abs(fy))
            worst = max(worst, scaled)
            if not scaled <= tolerance:
                mismatches.append(f"{x} against {y} ({scaled:.3g}):\n  {a}\n  {b}")
    return worst, mismatches


def rss_growth(call):
    """(RSS after the first 10 cycles, at the end) in KiB of a cycles call."""
    m = re.search(r"rss_after_10=(\d+) rss_end=(\d+)", call.result)
    return int(m.group(1)), int(m.group(2))
