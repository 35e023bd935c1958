# ruff: noqa: B018, E402  (notebook cells: a bare last expression is the cell's output; imports where used)
# %% [markdown]
# # dsmod in a notebook
#
# A session as it would run in Jupyter: load the shipped bucket demonstrations, train, look at the model,
# save and load it, reproduce to a new goal with a push, plot. Each `# %%` block is a cell; the last
# expression of a cell is shown as a notebook shows it (its repr, or the figure). `docs/notebook.md` is this
# file run by `python docs/notebook_render.py` (tests/test_api_notebook.py runs it in CI).
#
# Plots need the `plot` extra (`pip install 'dsmod[plot]'`, in `.[dev]`); dsmod never selects a matplotlib
# backend, so the notebook's own (inline) shows the figures.

# %%
import dsmod

demos = dsmod.load_demos("data/bucket/demos.lcmlog", robot="hoap2")
len(demos), demos[0]

# %% [markdown]
# Training reports its progress to a callback (here a list) or, without one, to the `logging` logger
# `dsmod.train`. K is chosen by the BIC elbow over 2..16 (README "Choosing K").

# %%
lines = []
model = dsmod.train(demos, robot="hoap2", progress=lines.append)
print(lines[0], "...", *lines[-2:], sep="\n")
model

# %%
from pathlib import Path

Path("out").mkdir(exist_ok=True)
model.save("out/bucket.npz")
model = dsmod.Model.load("out/bucket.npz")  # validated as the firmware's loader would
print(model.describe())

# %% [markdown]
# The model as in Fig. 7 of the paper: the hand's velocity per axis, the demonstrations (light), the GMR mean
# with its 2σ band and each component's 2σ ellipse.

# %%
model.plot(demos=demos)

# %% [markdown]
# Reproduce against the ideal plant to a handle 1 cm off the demonstrated ones, with a push on the shoulder at
# tick 60. The plot marks the push; γ is drawn where the controller uses it (velocity modulation, before T).

# %%
traj = dsmod.reproduce(model, goal_x=[0.10, 0.13, -0.03], perturb=(60, [0.0, 0.15, 0.0, 0.0, 0.0]))
traj

# %%
traj.plot(reference=dsmod.generalised_path(model))

# %% [markdown]
# The same run on the C runtime (the firmware's tick through cffi) ends at the same place.

# %%
traj_c = dsmod.reproduce(model, goal_x=[0.10, 0.13, -0.03], perturb=(60, [0.0, 0.15, 0.0, 0.0, 0.0]), engine="c")
gap = abs(traj_c.x[-1] - traj.x[-1]).max()
print(f"C and Python end within 1 µm of each other: {gap < 1e-6}")
