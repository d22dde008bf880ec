# ---
# jupyter:
#   jupytext:
#     formats: py:percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # cfmest in a notebook
#
# Ground reaction forces of OpenSim's gait2354 subject01 walk (its inverse kinematics), estimated from
# the kinematics alone, as pandas DataFrames. This file is a notebook in jupytext's "percent" format:
# open it in Jupyter with jupytext (`pip install jupytext`, then *Open as notebook*), in VS Code or
# Spyder (each `# %%` is a cell), or run it as a script (`python docs/notebook.py`). The test suite
# runs its cells (`tests/test_notebook.py`). It needs pandas and matplotlib
# (`pip install "cfmest[pandas]" matplotlib`).

# %%
import matplotlib

if __name__ == "__main__" or "get_ipython" not in globals():
    matplotlib.use("Agg")  # run as a script or a test: no window

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

import cfmest
from cfmest import Estimator, Model, data_path, motion_kinematics, read_storage

model = Model.from_osim(data_path("opensim-gait2354-subject01/subject01_simbody.osim"))
motion_file = data_path("opensim-gait2354-subject01/subject01_walk1_ik.mot")
estimator = Estimator(model)  # the command line's method (mode "contact")
estimate = estimator.estimate(motion_kinematics(model, motion_file))  # filtered as cfmest estimate: 6 Hz
estimate  # in Jupyter: a table of the headline figures (_repr_html_); print(estimate) gives one line

# %% [markdown]
# ## The tidy table
#
# `to_pandas()` gives the rows of `<stem>_grf.csv` (docs/outputs.md): one row per frame and foot, the
# force in N and in body weights, the centre of pressure in m (NaN while the foot carries no load),
# the free moment in N m and in body weight × height, the support state and the flags.

# %%
grf = estimate.to_pandas()
print(grf.attrs["normalisation"])
grf.head(6)

# %%
# vertical force (y is up in OpenSim models) per foot, in body weights, with pandas' own plotting
vertical = grf.pivot(index="time_s", columns="foot", values="force_y_BW")
ax = vertical.plot(title="estimated vertical ground reaction force")
ax.set_xlabel("time (s)")
ax.set_ylabel("force (body weights)")
plt.close(ax.figure)

# %%
# the time each foot carries load, and its peak
loaded = grf[grf["force_y_N"] > 20.0]
loaded.groupby("foot").agg(frames=("time_s", "size"), first_s=("time_s", "min"), last_s=("time_s", "max"),
                           peak_BW=("force_y_BW", "max"))

# %% [markdown]
# ## Joint moments, in N m and normalised
#
# `moments_to_pandas()` holds the `_id.sto` columns (OpenSim's names); `normalise="per_kg"` gives
# N m/kg, `normalise="bwh"` per cent of body weight × height (OpenCap's `BWht`). The height is measured
# on the model (`cfmest.model.height.model_height`); give `height_m=` to use the subject's own.

# %%
moments = estimate.moments_to_pandas(normalise="bwh")
knees = moments.set_index("time")[["knee_angle_r_moment", "knee_angle_l_moment"]]
ax = knees.plot(title="knee moments with the estimated loads")
ax.set_ylabel("% body weight x height")
plt.close(ax.figure)
knees.describe().loc[["min", "max"]]

# %% [markdown]
# ## A motion from a DataFrame
#
# A motion can come from a DataFrame (a `time` column or an index named `time`, one column per
# coordinate; say whether the angles are in degrees) or from an `opensim.TimeSeriesTable`. The same
# numbers give the same estimate, bit for bit.

# %%
# the .mot's data block (10 header lines); engine="python" reads each number exactly (the default C
# parser of pandas before 3.0 may differ in the last bit)
frame = pd.read_csv(motion_file, sep="\t", skiprows=10, engine="python")
print(list(frame.columns[:4]))
again = estimator.estimate(motion_kinematics(model, frame, in_degrees=True))
same = all(np.array_equal(getattr(estimate, name), getattr(again, name), equal_nan=True)
           for name in ("force", "cop", "free_moment", "joint_moments"))
print("the same estimate as from the file:", same)
assert same

# %% [markdown]
# ## Writing OpenSim files
#
# `cfmest.write_mot` and `cfmest.write_sto` write a Table, a DataFrame, a TimeSeriesTable or an
# Estimate (its ground reaction forces, or its joint moments) as OpenSim reads them. They write only
# where no file is, or over a file cfmest wrote (`overwrite=True` to replace another).

# %%
import tempfile
from pathlib import Path

out = Path(tempfile.mkdtemp())
cfmest.write_mot(out / "walk1_cfm.mot", estimate)
cfmest.write_sto(out / "walk1_id_bwh.sto", estimate.moments_table("bwh"))
back = read_storage(out / "walk1_cfm.mot")
print(back.columns[:3], len(back), "rows")
