"""Controller block (Fig. 5, middle), installed as ``hexapod_controllers``.

The repository keeps the design card's top-level ``controllers/`` folder; the package is
installed under the distinctive name ``hexapod_controllers`` so that it cannot collide with
another project's ``controllers`` module in site-packages.
"""

from hexapod_controllers.cascade import CONTROL_PARAMS, control_params, paper_control, saturate

__all__ = ["CONTROL_PARAMS", "control_params", "paper_control", "saturate"]
