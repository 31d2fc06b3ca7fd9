"""The job's own parameters, which no stage's work depends on: whether to cut, how fast an
emulated laser runs, and the station configuration's presets that give the layout's parameters."""
from __future__ import annotations

from .param import Param

CUT = Param("cut", bool, True, "cut the sheets (false: stop at ready_to_cut; cut later with rig resume)",
            switches=(("--cut", True, "cut the sheets (the default; rig resume: a job run with --no-cut)"),
                      ("--no-cut", False, "stop at ready_to_cut (cut later with rig resume --cut)")))
# With --sim and no --port, machine time runs this much faster.
SIM_TIME_SCALE = Param("sim_time_scale", float, 50.0, "with --sim and no --port: the emulated laser runs F times "
                       "faster than real time", flag="--sim-time-scale", metavar="F", low=0.0, low_open=True,
                       high=10_000.0)
SHEET_PRESET = Param("sheet_preset", str, None, "sheet preset of the station configuration ([sheets.NAME]): "
                     "gives sheet, margin and spacing", flag="--sheet", metavar="PRESET", config="sheet",
                     stored=False, allowed="a [sheets.NAME] of the station configuration")
MATERIAL_PRESET = Param("material_preset", str, None, "material preset of the station configuration "
                        "([materials.NAME]): gives material", flag="--material", metavar="NAME",
                        config="material", stored=False,
                        allowed="a [materials.NAME] of the station configuration")

#: In the order the job record keeps them.
PARAMS = (CUT, SIM_TIME_SCALE)
#: Read when the job is made.
PRESETS = (SHEET_PRESET, MATERIAL_PRESET)
