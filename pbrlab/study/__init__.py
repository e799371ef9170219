"""The concrete studies, computed here and drawn in :mod:`pbrlab.report`: the paper's (``paper``, its
claims in ``claims``) and those past the paper (``beyond``: the robustness sweep and the followed setpoint)."""
