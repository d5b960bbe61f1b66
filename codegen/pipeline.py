"""The one pipeline from a parameter set to its generated C: derive, CasADi functions, hover trim,
linearisation, C sources.

``quadgen build`` (:func:`quadgen.codegen.build.build`, which also writes and verifies a folder),
:func:`quadgen.codegen.compiled.compile_model` (the C compiled into the cache) and
:func:`quadgen.codegen.fmu.export_fmu` (the C inside an FMU) all start from :func:`generate`, so
the C they hold is the same for the same parameters: the hover trim at the origin, yaw 0, and A,
B linearised there without discretisation.  A vehicle whose hover needs rotor speeds beyond the
actuator limits (:func:`quadgen.codegen.trim.limit_violation`) gets its C without trim constants
and A, B, and :attr:`GeneratedModel.no_hover` says why.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from quadgen.codegen.c_code import CSources, generate_c
from quadgen.codegen.functions import ModelFunctions, build_functions
from quadgen.codegen.linearize import LinearModel, linearize
from quadgen.codegen.trim import TrimResult, limit_violation, solve_trim
from quadgen.model.errors import QuadgenWarning
from quadgen.model.parameters import Parameters
from quadgen.model.quadrotor import build_model

# Below this thrust-to-weight at V_nom the build warns: little thrust is left for control.
LOW_THRUST_TO_WEIGHT = 1.3


@dataclass(frozen=True)
class GeneratedModel:
    """Every product of :func:`generate`.

    Attributes
    ----------
    functions : ModelFunctions
        The derived model (``functions.model``) and its CasADi functions.
    trim : TrimResult
        The hover trim as solved, also where it breaks the actuator limits (for reports).
    no_hover : str | None
        Why the vehicle cannot hover within its limits, or None.
    lin : LinearModel | None
        A, B at the trim; None where there is no hover.
    sources : CSources
        The generated header and source.
    """

    functions: ModelFunctions
    trim: TrimResult
    no_hover: str | None
    lin: LinearModel | None
    sources: CSources

    @property
    def params(self) -> Parameters:
        return self.functions.model.params

    @property
    def hover(self) -> TrimResult | None:
        """The trim the C holds as constants: :attr:`trim`, or None where there is no hover."""
        return None if self.no_hover is not None else self.trim

    def warn(self, stacklevel: int = 2) -> None:
        """Warn (:class:`QuadgenWarning`) where the vehicle cannot hover within its limits, or
        has a thrust-to-weight at V_nom below LOW_THRUST_TO_WEIGHT (the build's warnings)."""
        params = self.params
        if self.no_hover is not None:
            warnings.warn(
                f"{params.source}: no hover trim: {self.no_hover}; building the model and C without trim point and A, B",
                QuadgenWarning,
                stacklevel=stacklevel + 1,
            )
        elif self.trim.thrust_to_weight < LOW_THRUST_TO_WEIGHT:
            warnings.warn(
                f"{params.source}: thrust-to-weight at V_nom is {self.trim.thrust_to_weight:.3g}, below "
                f"{LOW_THRUST_TO_WEIGHT:g}: the thrust above hover left for control is only "
                f"{100 * (self.trim.thrust_to_weight - 1):.0f} % of the weight",
                QuadgenWarning,
                stacklevel=stacklevel + 1,
            )


def generate(params: Parameters) -> GeneratedModel:
    """Derive the model of ``params``, its CasADi functions, the hover trim, A and B, and the C.

    Raises
    ------
    QuadgenError
        If the trim does not converge (a vehicle that cannot hover at all says why in one line).
    """
    functions = build_functions(build_model(params))
    trim = solve_trim(functions)
    no_hover = limit_violation(params, trim)
    lin = linearize(functions, trim) if no_hover is None else None
    sources = generate_c(functions, None if lin is None else trim, lin, no_hover)
    return GeneratedModel(functions, trim, no_hover, lin, sources)
