"""
# A tuned glockenspiel

A glockenspiel of aluminium bars tuned like a marimba (1 : 4 : 10 overtones), as STL + WAV.

Each bar is cut from aluminium plate (E = 69 GPa, ν = 0.33, ρ = 2700 kg/m³) along a rectangle
and undercut by a thickness field (manifold harmonics of the outline); the subspace projection
optimizer (Musialski et al. 2016) tunes its first three vertical bending modes to the note and
its 4th and 10th harmonics. Writes per bar a result directory (bar.stl in mm, the spectrum plot
with the targets and the struck sound), then a melody played on all bars.

    python docs/examples/plot_glockenspiel.py

``TORCHFEM_EXAMPLE_SMALL=1``: one bar on a coarse mesh (for tests); ``TORCHFEM_EXAMPLE_OUT=DIR``:
the output folder (default ``out/glockenspiel``).
"""

import json
import os
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import torch

from designs.frequency import Problem, Settings, run, synthesize, write_wav

torch.set_default_dtype(torch.float64)
SMALL = os.environ.get("TORCHFEM_EXAMPLE_SMALL") == "1"
OUT = Path(os.environ.get("TORCHFEM_EXAMPLE_OUT", "out/glockenspiel"))
OUT.mkdir(parents=True, exist_ok=True)

# %%
# Each bar is one design run (a few seconds); its partials feed the melody below.

# A minor pentatonic from A4; bar length scales like 1/sqrt(f) (bending: f ∝ t / L²)
notes = (
    {"A4": 440.0}
    if SMALL
    else {"A4": 440.0, "C5": 523.25, "D5": 587.33, "E5": 659.26, "G5": 783.99}
)
report, sounds = {}, []
for name, pitch in notes.items():
    problem = Problem(
        shape="bar",
        targets=[pitch, 4 * pitch, 10 * pitch],
        length=0.24 * float(np.sqrt(440.0 / pitch)),
        width=0.04,
        thickness=0.01,
        mesh_size=0.012 if SMALL else 0.008,
        n_harmonics=16,
    )
    result = run(problem, Settings(progress=False), out=OUT / name)
    s = result.summary()
    report[name] = {k: s[k] for k in ("targets_hz", "achieved_hz", "max_rel_error", "time_s")}
    print(
        f"{name}: "
        + ", ".join(f"{f:.1f}" for f in result.achieved)
        + f" Hz (max error {s['max_rel_error']:.2%}, {s['time_s']:.1f} s) -> "
        + str(result.files["sound.wav"])
    )
    # the bar's partials with their strike amplitudes (a strike 15 % off centre), for the melody
    sounds.append((result.frequencies, result.amplitudes))

# %%
# A melody: every bar in turn, then back down
rate, step = 44100, 0.35
order = list(range(len(sounds))) + list(range(len(sounds) - 2, -1, -1))
melody = np.zeros(int((len(order) * step + 1.5) * rate))
for k, i in enumerate(order):
    y = synthesize(*sounds[i], duration=1.5, rate=rate)
    start = int(k * step * rate)
    melody[start : start + len(y)] += y
write_wav(OUT / "melody.wav", melody / np.abs(melody).max(), rate)
(OUT / "glockenspiel.json").write_text(json.dumps(report, indent=2))
print(f"wrote {OUT}/melody.wav and {len(notes)} tuned bars")

# %%
# The melody, synthesized from the tuned bars' partials:
#
# <audio controls src="melody.wav"></audio>
#
# The A4 bar struck alone ([its STL](plot_glockenspiel/A4/bar.stl), in mm):
#
# <audio controls src="A4/sound.wav"></audio>
#
# and its spectrum with the three targets:

image = plt.imread(OUT / "A4" / "spectrum.png")
plt.figure(figsize=(image.shape[1] / 100, image.shape[0] / 100)).figimage(image)
