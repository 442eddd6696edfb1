"""A generator of MVC recordings as clinics export them (for the tests).

Written independently of nrm's emulator: the moment is eq. (13)'s product
form written out here (a first-order rise times an exponential fatigue),
on a baseline with an offset and optionally a drift, with white Gaussian
noise, a first-order release, and what real exports hold: a device's
low-pass filter (moving average or Butterworth, causal as in a device),
spikes, dropouts, clipping, a second contraction, device-style files
(metadata lines, semicolons and decimal commas, ms, unit rows, summary
lines, .xlsx).

Units: time [s], moment [N.m].
"""

import numpy as np
from scipy.signal import butter, lfilter

TRUTH = dict(M_max=120.0, T_s=0.1, fit_min=0.6, T_fat=8.0)


def curve(t, M_max, T_s, fit_min, T_fat):
    """Eq. (13) written out: M_max (1 - e^(-t/T_s)) (fit_min + (1 - fit_min) e^(-t/T_fat))."""
    t = np.clip(t, 0.0, None)
    return M_max * (1 - np.exp(-t / T_s)) * (fit_min + (1 - fit_min) * np.exp(-t / T_fat))


def recording(seed=0, rate=200.0, duration=25.0, pre=2.0, post=2.0, offset=5.0, noise=1.0,
              release_tau=0.08, theta=None, drift=0.0, moving_average=None, butterworth=None,
              spikes=(), dropouts=(), clip=None, second=None, noise_rng=None, tremor=None,
              wavering=None):
    """(t [s], moment [N.m], onset [s], release [s]) of one clinic recording.

    spikes: (time since onset [s], values added [N.m]) pairs; dropouts:
    (time since onset [s], samples) read as 0; clip: the sensor's maximum
    [N.m]; second: (start [s] on the recording's clock, duration [s]) of a
    second contraction; moving_average: its width [samples]; butterworth:
    (order, cut-off [Hz]); tremor: (amplitude [N.m], frequency [Hz]) of a
    physiological tremor during the contraction; wavering: the SD [N.m] of a
    slow fluctuation of the effort (five sines of 0.3-2 Hz) during it.
    """
    rng = np.random.default_rng(seed) if noise_rng is None else noise_rng
    theta = dict(TRUTH if theta is None else theta)
    end = pre + duration + post + (0 if second is None else second[1] + 2.0 + post)
    t = np.arange(0.0, end, 1.0 / rate)
    t = t + rng.uniform(0, 1.0 / rate)          # the onset falls between samples
    m = np.zeros_like(t)
    for start, length in [(pre, duration)] + ([] if second is None else [second]):
        s = t - start
        on = (s > 0) & (s <= length)
        m[on] += curve(s[on], **theta)
        after = s > length
        m[after] += curve(np.array([length]), **theta)[0] * np.exp(-(s[after] - length)
                                                                  / release_tau)
    m = m + offset + drift * t + noise * rng.standard_normal(t.size)
    if tremor or wavering:
        own = np.random.default_rng(10_000 + seed)      # the noise stays that of the seed
        during = (t > pre) & (t < pre + duration)
        if tremor:
            m += np.where(during, tremor[0] * np.sin(2 * np.pi * tremor[1] * t
                                                     + own.uniform(0, 2 * np.pi)), 0.0)
        if wavering:
            f, ph = own.uniform(0.3, 2.0, 5), own.uniform(0, 2 * np.pi, 5)
            w = sum(np.sin(2 * np.pi * fi * t + p) for fi, p in zip(f, ph)) / np.sqrt(2.5)
            m += np.where(during, wavering * w, 0.0)
    if moving_average:
        m = lfilter(np.ones(moving_average) / moving_average, [1.0], m)
        m[:moving_average] = m[moving_average]
    if butterworth:
        order, fc = butterworth
        b, a = butter(order, fc / (rate / 2))
        m = lfilter(b, a, m - m[0]) + m[0]
    for at, values in spikes:
        i = int(np.searchsorted(t, pre + at))
        m[i:i + len(values)] += values
    for at, count in dropouts:
        i = int(np.searchsorted(t, pre + at))
        m[i:i + count] = 0.0
    if clip is not None:
        m = np.minimum(m, clip)
    return t, m, pre, pre + duration


def write(path, t, m, style="csv", summary=False):
    """Write a device-style export of (t [s], m [N.m]); returns the path.

    Styles: "csv" (time_s,moment_Nm), "device" (metadata lines, semicolons,
    decimal commas, time in ms), "units-row" (tab, names then units),
    "xlsx" (a workbook with metadata rows). ``summary``: lines after the
    data as devices append them.
    """
    path = str(path)
    if style == "xlsx":
        from openpyxl import Workbook
        wb = Workbook()
        ws = wb.active
        ws.title = "MVC"
        ws.append(["Patient", "P-17"])
        ws.append(["Device", "Isokinetic 3000"])
        ws.append(["Time [s]", "Torque [Nm]"])
        for a, b in zip(t, m):
            ws.append([float(a), float(b)])
        if summary:
            ws.append(["Mean", float(np.mean(m))])
        other = wb.create_sheet("Notes")
        other.append(["nothing", "here"])
        wb.save(path)
        return path
    with open(path, "w", encoding="utf-8") as f:
        if style == "csv":
            f.write("time_s,moment_Nm\n")
            f.writelines(f"{a:.6f},{b:.5f}\n" for a, b in zip(t, m))
            if summary:
                f.write(f"mean,{np.mean(m):.3f}\nmax,{np.max(m):.3f}\n")
        elif style == "device":
            f.write("Patient;P-17\nDevice;Isokinetic 3000\nRate;{:g} Hz\n\n".format(
                round(1 / float(np.median(np.diff(t))))))
            f.write("Zeit (ms);Drehmoment (Nm)\n")
            f.writelines(f"{1000 * a:.3f};{b:.4f}\n".replace(".", ",") for a, b in zip(t, m))
            if summary:
                f.write(f"Mittelwert;{np.mean(m):.2f}\n".replace(".", ","))
        elif style == "units-row":
            f.write("Time\tMoment\ns\tNm\n")
            f.writelines(f"{a:.5f}\t{b:.4f}\n" for a, b in zip(t, m))
            if summary:
                f.write(f"Peak\t{np.max(m):.2f}\n")
        else:
            raise ValueError(style)
    return path
