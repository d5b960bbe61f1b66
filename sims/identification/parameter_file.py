"""The identified vehicle as a parameter file: the base file with the estimates in place, and
their provenance in comments (docs/how-to/identify.md "The report and the identified file").

Where the estimates go:

- ``b_i`` and ``d_i``: rotor i's table (``b``, ``d``; a shorthand frame becomes its four tables);
- ``b`` and ``d``: the ``[propeller]`` CT and CP that give them with its D and rho
  (CT = b (2 pi)^2 / (rho D^4), CP = d (2 pi)^3 / (rho D^5)), or, for rotors whose tables give
  their own coefficients, each such table's ``b`` and ``d``;
- ``Ix``, ``Iy``, ``Iz``: ``[body]``;
- ``tau``: ``[motor] tau`` (the lag of ``speed_command`` and ``motor_command`` inputs);
- ``thrust_model_factor``: ``[motor] thrust_model_factor`` (PX4's THR_MDL_FAC);
- with normalised commands, ``[motor] full_speed``: the speed of a full command the fit used, so
  that the file's motor_command plant has the identified thrust curve (its computed default
  would move with the identified d);
- the drag coefficients ``c_Dx`` .. ``k_h``: ``[aero]``, in SI (a value the base file gave with
  a unit string is replaced by the number).  A negative estimate, which the table does not
  allow, is refused.

Accelerometer offsets are the sensor's, not the vehicle's: the report gives them, the file not.
"""

from __future__ import annotations

import math
import tomllib

from quadgen.model.errors import QuadgenError
from quadgen.model.parameter_text import parameter_file_text
from quadgen.model.parameters import parse_parameters
from quadgen.sims.identification.estimate import AERO, PER_ROTOR, Identification

_ROTOR_PROPELLER = ("D", "CT", "CP")


def identified_file(result: Identification, base_text: str, base_name: str, provenance: list[str]) -> str:
    """The text of the identified parameter file (see the module docstring); ``provenance`` are
    the header lines that name the logs (name, sha256, windows) and the settings."""
    base = tomllib.loads(base_text)
    rotors = base.pop("rotor", [])
    est = result.estimates
    comments: dict[tuple[str, str], str] = {}

    def note(e) -> str:
        lo, hi = e.interval
        return f"identified: {e.value:.6g} {e.unit}, 95 % [{lo:.6g}, {hi:.6g}]; the base file's {e.start:.6g}"

    params = result.params
    per_rotor = {n: e for n, e in est.items() if PER_ROTOR.match(n)}
    if per_rotor and not rotors:  # a shorthand frame: its four rotors as tables, to hold their own b, d
        from quadgen.model.rotational_forms import ROTATIONAL_FORMS

        rotors = [{"position": list(g.position), "spin": g.spin} for g in params.geometry]
        base.get("model", {}).pop("frame", None)
        base.get("body", {}).pop("l", None)
        if not ROTATIONAL_FORMS[params.options.rotation].any_airframe:
            base.setdefault("model", {})["rotation"] = next(n for n, f in ROTATIONAL_FORMS.items() if f.any_airframe)
    for name, e in per_rotor.items():
        coefficient, index = PER_ROTOR.match(name).groups()
        rotor = rotors[int(index) - 1]
        if any(k in rotor for k in _ROTOR_PROPELLER):  # its own propeller gives way to its b and d
            coefficients = params.rotor(int(index))
            for key in _ROTOR_PROPELLER:
                rotor.pop(key, None)
            rotor.setdefault("b", coefficients.b)
            rotor.setdefault("d", coefficients.d)
        rotor[coefficient] = e.value
        comments[("rotor", f"{index}.{coefficient}")] = note(e)
    own = [bool(set(r) & {"b", "d", *_ROTOR_PROPELLER}) for r in rotors]
    for name in ("b", "d"):
        if name not in est:
            continue
        e = est[name]
        for i, rotor in enumerate(rotors):
            if own[i]:
                for key in _ROTOR_PROPELLER:  # the table's own propeller gives way to its b and d
                    rotor.pop(key, None)
                rotor[name] = e.value
                comments[("rotor", f"{i + 1}.{name}")] = note(e)
        if not all(own) or not rotors:
            prop = base.setdefault("propeller", {})
            rho, diameter = params["rho"], params["D"]
            if name == "b":
                prop["CT"] = e.value * (2 * math.pi) ** 2 / (rho * diameter**4)
                comments[("propeller", "CT")] = f"b = CT rho D^4 / (2 pi)^2: {note(e)}"
            else:
                prop["CP"] = e.value * (2 * math.pi) ** 3 / (rho * diameter**5)
                comments[("propeller", "CP")] = f"d = CP rho D^5 / (2 pi)^3: {note(e)}"
    for name in ("Ix", "Iy", "Iz"):
        if name in est:
            base.setdefault("body", {})[name] = est[name].value
            comments[("body", name)] = note(est[name]) + (
                f" (Iz = {result.settings.inertia_ratio:g} (Ix + Iy) / 2)" if est[name].derived else ""
            )
    if "tau" in est:
        base.setdefault("motor", {})["tau"] = est["tau"].value
        comments[("motor", "tau")] = note(est["tau"])
    if "thrust_model_factor" in est:
        base.setdefault("motor", {})["thrust_model_factor"] = est["thrust_model_factor"].value
        comments[("motor", "thrust_model_factor")] = note(est["thrust_model_factor"])
    if result.normalized:  # the speed of a full command b and f refer to, whatever d now computes
        base.setdefault("motor", {})["full_speed"] = result.settings.full_speed
        comments[("motor", "full_speed")] = (
            "the speed of a full command the identification used (--full-speed, or the base file's), which b "
            "and f refer to"
        )
    for name in AERO:
        if name not in est:
            continue
        e = est[name]
        if e.value < 0:
            raise QuadgenError(
                f"{name} = {e.value:.4g} +- {e.se:.2g} {e.unit}: a negative drag coefficient, which the model's "
                f"[aero] table does not allow; the log disagrees with the model's term (an accelerometer offset? "
                f"try --accel-bias), or leave {name} out of --estimate"
            )
        base.setdefault("aero", {})[name] = e.value
        comments[("aero", name)] = note(e)
    header = [
        f"quadgen parameter file identified from flight logs (quadgen identify), from the base {base_name}.",
        *provenance,
        (
            "Estimates: equation error on the IMU (docs/how-to/identify.md); 95 % intervals from the"
            if result.method == "equation error"
            else "Estimates: output error on the IMU, multiple shooting (docs/how-to/identify.md); 95 % intervals from the"
        ),
        f"Gauss-Newton covariance corrected for the residuals' autocorrelation ({result.lags} lags).",
        "Numbers are SI unless they carry a unit string; pint converts those to SI on reading.",
    ]
    text = parameter_file_text(header, base, rotors, comments=comments)
    parse_parameters(tomllib.loads(text), "the identified file")  # it loads, or identification fails here
    return text
