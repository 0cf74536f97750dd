"""Real blocks with ground control, for the CLI and for research scripts.

    prep = prepare_block(problem, control, diagnosis)        # the shared problem (adjust)
    est = adjust_estimated(prep, accuracy="estimate")        # variance components + snooping
    est.components, est.rejections, est.run.control          # what the report prints
    stats = block_statistics(est.run.result, prep, prep.marker_obs, "huber", 3.0)
    cam = select_camera_model(prep, lambda p, **kw: adjust_estimated(p, **kw))

Modules: control (the control checked against the block's rays), adjust (prepare_block,
run_block, leave_one_out), statistics (redundancy numbers, variance components, normalised
residuals), estimation (adjust_estimated), camera_model (additional-parameter tests), report.
The workflows built on them (load, adjust, write: what `jaxcal adjust --gcp` and `jaxcal
compare` run) are `jaxcal.workflows.block` and `jaxcal.workflows.compare`; `workflow` and
`compare` here are aliases of those for existing scripts.
"""

from .adjust import leave_one_out as leave_one_out, prepare_block as prepare_block
from .adjust import run_block as run_block
from .camera_model import select_camera_model as select_camera_model
from .estimation import adjust_estimated as adjust_estimated
from .statistics import block_statistics as block_statistics
