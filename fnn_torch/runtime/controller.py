"""``OnnxController``: load a ``controller.onnx`` (contract ``fnn_torch.controller/5``, ``/4``, ``/3``, ``/2`` or
``/1``) and run it.

Numpy and onnxruntime only. ``step`` takes one vehicle's readings (1-D arrays) or a batch (2-D arrays);
the single-vehicle path reuses preallocated input buffers so a control loop allocates nothing per call.
A contract-2 or later file also reads the altimeter (``step(..., altitude)``); a contract-1 file has no such
input. A contract-3 file holds the sonar hold and the trap escape: the controller keeps the file's state for
the batch it flies (``state``), feeds it back each call, and ``reset()`` starts a new mission. A contract-4
file also reads the velocity over ground (``step(..., velocity=...)``; NaN, or none given: unknown). A contract-5
file is a contract-4 file whose state also holds the escape's memory of a lost side echo.
"""

from __future__ import annotations

from dataclasses import MISSING, dataclass, fields
from pathlib import Path

import numpy as np

from fnn_torch.contract import (
    CONTRACT_V1,
    CONTRACT_V4,
    INPUTS,
    LEGACY_STOP_RULE,
    OUTPUT,
    OUTPUTS,
    STATEFUL,
    STATES,
    VELOCITY,
)

CONTRACTS = tuple(INPUTS)


class ContractError(ValueError):
    """The file is not a controller of a ``fnn_torch.controller`` contract; the message says why."""


@dataclass(frozen=True)
class ControllerMetadata:
    """What the controller was trained for (the ONNX file's metadata_props)."""

    contract: str
    sonar_range_m: float
    sonar_side_angle_deg: float
    vehicle_length_m: float
    control_period_s: float
    max_heading_change_deg: float
    max_pitch_change_deg: float
    max_pitch_deg: float
    max_speed_mps: float
    max_accel_mps2: float
    package_version: str
    run: str
    min_altitude_m: float | None = None  # contract 2: below this altitude P >= 0
    stop_margin_m: float | None = None  # the stop envelope, if the file has one (contract.stop_speed)
    stop_beams: str | None = None  # the echoes it reads: "path", "all" five or "forward" (contract.nearest_echo)
    stop_width_m: float | None = None  # the half-width of the path (stop_beams "path")
    stop_height_m: float | None = None  # its half-height (S4, S5; absent: stop_width_m, as files before it read)
    max_brake_mps2: float | None = None  # the deceleration the envelope brakes with (absent: max_accel_mps2)
    min_steerage_mps: float | None = None  # below this speed the vehicle cannot turn (absent: 0, it turns at rest)
    state_layout: str | None = None  # contract 3: the names of the state's columns, comma-separated
    state_initial: str | None = None  # contract 3: the state that starts a mission, comma-separated
    hold_periods: float | None = None  # contract 3: the sonar hold in the file (runtime.SonarHold)
    hold_confirm: float | None = None
    hold_stopped_periods: float | None = None  # the hold of a vehicle at rest (absent: hold_periods, at rest too)
    hold_stopped_mps: float | None = None
    hold_stopped_confirm: float | None = None
    escape: str | None = None  # contract 3: the trap escape's settings in the file ("hemmed_m=25.0,...")
    # contracts 4 and 5: the drift correction's floor and limit (contract.drift_angles)
    drift_min_mps: float | None = None
    drift_max_deg: float | None = None

    @classmethod
    def from_props(cls, props: dict[str, str], path) -> ControllerMetadata:
        contract = props.get("contract")
        required = [f.name for f in fields(cls) if f.default is MISSING]
        required += [k for k in ("max_brake_mps2", "min_steerage_mps") if k in props]  # written since contract 3
        required += [k for k in ("hold_stopped_periods", "hold_stopped_mps", "hold_stopped_confirm")
                     if k in props]  # written since the hold at rest
        if contract != CONTRACT_V1:
            required.append("min_altitude_m")
        if contract in STATEFUL:
            required += ["state_layout", "state_initial", "hold_periods", "hold_confirm", "escape"]
        if contract in VELOCITY:
            required += ["drift_min_mps", "drift_max_deg"]
        if "stop_margin_m" in props:  # a file with the stop envelope states its margin (and its rule, but one
            required.append("stop_margin_m")  # written before the rule was a key read S3 alone)
            props = {k: str(v) for k, v in LEGACY_STOP_RULE.items()} | props
            required += ["stop_beams", "stop_width_m"] + (["stop_height_m"] if "stop_height_m" in props else [])
        missing = [name for name in required if name not in props]
        if missing:
            raise ContractError(f"{path}: metadata_props lack {missing} (contract {contract})")
        values = {}
        for f in fields(cls):
            if f.name not in required:
                continue
            raw = props[f.name]
            if "float" in str(f.type):
                try:
                    values[f.name] = float(raw)
                except ValueError:
                    raise ContractError(f"{path}: metadata {f.name}={raw!r} is not a number") from None
            else:
                values[f.name] = raw
        meta = cls(**values)
        if contract in STATEFUL and tuple(meta.state_layout.split(",")) != STATES[contract]:
            raise ContractError(f"{path}: state_layout is {meta.state_layout!r}, expected "
                                f"{','.join(STATES[contract])!r}")
        if contract in STATEFUL and len(meta.state_initial.split(",")) != len(STATES[contract]):
            raise ContractError(f"{path}: state_initial has {len(meta.state_initial.split(','))} values, expected "
                                f"{len(STATES[contract])} (one per column of state_layout)")
        return meta

    @property
    def braking_mps2(self) -> float:
        """The deceleration the file's envelope and escape brake with."""
        return self.max_accel_mps2 if self.max_brake_mps2 is None else self.max_brake_mps2

    @property
    def steerage_mps(self) -> float:
        """The speed below which the vehicle cannot turn (0 for a file that does not say)."""
        return self.min_steerage_mps or 0.0

    def initial_state(self) -> np.ndarray:
        """Contract 3: the state (S,) float32 that starts a mission."""
        if self.state_initial is None:
            raise ValueError(f"a {self.contract} file has no state")
        return np.array([float(x) for x in self.state_initial.split(",")], dtype=np.float32)

    def hold_settings(self) -> dict:
        """Contract 3: the sonar hold's settings in the file (``runtime.SonarHold``'s keywords): a file written
        before the hold at rest holds as long at rest as under way."""
        if self.hold_periods is None:
            raise ValueError(f"a {self.contract} file has no sonar hold")
        periods = int(self.hold_periods)
        at_rest = {} if self.hold_stopped_mps is None else {"stopped_mps": self.hold_stopped_mps}
        if self.hold_stopped_confirm is not None:
            at_rest["stopped_confirm"] = int(self.hold_stopped_confirm)
        return {"range_m": self.sonar_range_m, "period_s": self.control_period_s, "hold_periods": periods,
                "confirm": int(self.hold_confirm), **at_rest,
                "stopped_periods": periods if self.hold_stopped_periods is None else int(self.hold_stopped_periods)}

    def escape_settings(self) -> dict:
        """Contract 3: the trap escape's settings in the file (``runtime.TrapEscape``'s keywords)."""
        from fnn_torch.runtime.escape import PERIODS

        pairs = (item.split("=", 1) for item in (self.escape or "").split(",") if item)
        return {k: (int(v) if k in PERIODS else float(v)) for k, v in pairs}


class OnnxController:
    """The trained controller as a callable: ``command = controller(sonar, target_angle, speed[, altitude])``.

    Use ``OnnxController.load(path)``. Inputs are ranges in metres (S1 front-left, S2 front-right, S3
    forward, S4 forward-up, S5 forward-down; +inf = no return, -inf = too close, NaN = invalid, taken as
    an obstacle at 0 m), target angles T_H, T_V in degrees, speed in m/s, and for a contract-2 file the
    altimeter's range in metres (NaN = invalid, taken as 0 m: no nose-down); the command is H deg, P deg,
    V m/s. ``reads_altitude`` says whether the file takes the altitude; ``reads_velocity`` whether it takes the
    velocity over ground (contract 4: (forward, left, up) m/s in the body frame, NaN where the log has no
    bottom lock; without it, or with ``velocity=False``, the file is fed NaN: the contract-3 command).

    One controller per thread: a call copies its vehicle's readings into buffers that the controller keeps
    bound to onnxruntime, so two threads stepping one controller at once can mix their readings.
    """

    def __init__(self, session, metadata: ControllerMetadata, path: str = "", model: bytes | None = None,
                 threads: int = 1, escape: bool = True, velocity: bool = True) -> None:
        self.session, self.metadata, self.path = session, metadata, path
        self._model, self._threads = model, threads  # what a pickled copy loads (another process's)
        self.stateful = metadata.contract in STATEFUL
        self.inputs = INPUTS[metadata.contract][:4 if self.stateful else None]  # what step takes: no state
        self.reads_altitude = metadata.contract != CONTRACT_V1
        self.has_velocity = metadata.contract in VELOCITY
        self.velocity = bool(velocity)  # False: the file is fed NaN (unknown) whatever the caller gives
        self.escape = bool(escape)  # contract 3: False starts every mission with the escape off (escape_on 0)
        self._out = [name for name, _ in OUTPUTS[metadata.contract]]
        # one vehicle: the inputs are bound once (IO binding) to views of one preallocated row, so a control
        # loop copies its readings in and allocates nothing but the returned command
        row, start = np.zeros(sum(width for _, width in self.inputs), dtype=np.float32), 0
        self._binding = session.io_binding()
        self._one_in = []  # the row's view (width,) each input is copied into
        for name, width in self.inputs:
            self._binding.bind_cpu_input(name, row[start:start + width].reshape(1, width))
            self._one_in.append(row[start:start + width])
            start += width
        self._one_out = np.zeros((1, OUTPUT[1]), dtype=np.float32)
        self._binding.bind_output(OUTPUT[0], "cpu", 0, np.float32, list(self._one_out.shape),
                                  self._one_out.ctypes.data)
        self._one_command = self._one_out[0]
        self.state = None  # contract 3: the state (N, S) of the batch being flown; None: a new mission
        self._initial = None
        if self.stateful:  # one vehicle's state in and out, bound once too: each call copies out to in
            self._initial = metadata.initial_state()
            if not self.escape:
                self._initial[STATES[metadata.contract].index("escape_on")] = 0.0
            self._one_state, self._one_state_out = (np.zeros((1, len(self._initial)), np.float32) for _ in range(2))
            self._binding.bind_cpu_input("state", self._one_state)
            self._binding.bind_output("state_out", "cpu", 0, np.float32, list(self._one_state.shape),
                                      self._one_state_out.ctypes.data)
        if self.has_velocity:  # one vehicle's velocity, bound once: NaN (unknown) unless a call gives it
            self._one_velocity = np.full((1, 3), np.nan, np.float32)
            self._binding.bind_cpu_input("velocity", self._one_velocity)
        import onnxruntime as ort  # loaded with the session; imported here, as in load, to keep the module light

        self._run_options = ort.RunOptions()
        self._run_bound = _bound_runner(session, self._binding, self._run_options)

    @property
    def reads_velocity(self) -> bool:
        """Whether a simulator should pass the velocity over ground (a contract-4 or -5 file flown with it)."""
        return self.has_velocity and self.velocity

    @classmethod
    def load(cls, path: str | Path, threads: int = 1, escape: bool = True, velocity: bool = True) -> OnnxController:
        """Open and validate ``path``; ``threads`` = onnxruntime intra-op threads (1 suits a control loop);
        ``escape=False``: a stateful file (contract 3 to 5) flies with its trap escape off (its sonar hold still on);
        ``velocity=False``: a contract-4 or -5 file is fed no velocity over ground (NaN, as with no bottom lock)."""
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"controller file not found: {path}")
        return cls._from_bytes(path.read_bytes(), str(path), threads, escape, velocity)

    @classmethod
    def _from_bytes(cls, model: bytes, path: str, threads: int, escape: bool = True,
                    velocity: bool = True) -> OnnxController:
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        try:
            session = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
        except Exception as err:  # onnxruntime raises its own exception types for unreadable files
            raise ContractError(f"{path} is not a readable ONNX model ({type(err).__name__}: "
                                f"{str(err).splitlines()[0][:200]})") from None
        props = session.get_modelmeta().custom_metadata_map
        if props.get("contract") not in CONTRACTS:
            raise ContractError(f"{path}: contract is {props.get('contract')!r}, expected one of {list(CONTRACTS)}")
        _check_io(session, path, INPUTS[props["contract"]], OUTPUTS[props["contract"]])
        return cls(session, ControllerMetadata.from_props(props, path), path, model, threads, escape, velocity)

    def __reduce__(self):
        """A pickled controller is its file's bytes, loaded again where it is unpickled (a session is not
        picklable), with a new mission's state; a controller built around a session of one's own cannot travel."""
        if self._model is None:
            raise TypeError("an OnnxController not made by OnnxController.load cannot be pickled")
        return OnnxController._from_bytes, (self._model, self.path, self._threads, self.escape, self.velocity)

    def with_escape(self, escape: bool) -> OnnxController:
        """This controller with its trap escape on or off (contracts 3 to 5), sharing the session; itself if
        unchanged."""
        return self.with_stages(escape, self.velocity)

    def with_stages(self, escape: bool, velocity: bool) -> OnnxController:
        """This controller with its trap escape and its velocity input on or off, sharing the session; itself if
        unchanged (a file without the velocity input ignores ``velocity``)."""
        velocity = bool(velocity) if self.has_velocity else self.velocity
        if (bool(escape), velocity) == (self.escape, self.velocity):
            return self
        return OnnxController(self.session, self.metadata, self.path, self._model, self._threads, escape, velocity)

    resets_alone = True  # ``reset()`` needs no simulator context (a wrapping stage may call it)

    def reset(self, ctx=None) -> None:
        """A new mission (contract 3: the state back to the file's initial one; a stateless file has nothing to
        reset). Given the simulator's ``ctx``, the state is made for its batch, with the escape off for the
        flights that the simulator holds in their vertical plane (they cannot turn)."""
        self.state = None
        if self.stateful and ctx is not None:
            state = np.tile(self._initial, (len(ctx.scenarios), 1))
            state[:, STATES[self.metadata.contract].index("can_turn")] *= [s.plane != "vertical" for s in ctx.scenarios]
            self.state = state

    def _state_for(self, n: int) -> np.ndarray:
        """The state of a batch of ``n``: the one flown so far, or a new mission's for a batch of another size."""
        if self.state is None or self.state.shape[0] != n:
            self.state = np.tile(self._initial, (n, 1))
        return self.state

    def __call__(self, sonar, target_angle, speed, altitude=None, velocity=None) -> np.ndarray:
        return self.step(sonar, target_angle, speed, altitude, velocity)

    def step(self, sonar, target_angle, speed, altitude=None, velocity=None) -> np.ndarray:
        """Command(s) for one vehicle (1-D inputs -> (3,)) or a batch ((N, 5), (N, 2), (N, 1) [, (N, 1)] ->
        (N, 3)). ``altitude`` is required by a contract-2 or later file and refused by a contract-1 file;
        ``velocity`` ((3,) or (N, 3) m/s) is read by a contract-4 or -5 file and refused by another."""
        values = (sonar, target_angle, speed) if altitude is None else (sonar, target_angle, speed, altitude)
        if len(values) != len(self._one_in):
            raise self._altitude_error()
        for view, value in zip(self._one_in, values, strict=True):  # one vehicle, float32 arrays: copied in
            if type(value) is not np.ndarray or value.dtype is not _FLOAT32 or value.shape != view.shape:
                return self._step_checked(values, velocity)
            view[...] = value
        if velocity is None:
            if self.has_velocity:
                self._one_velocity[0] = np.nan
        elif (self.has_velocity and type(velocity) is np.ndarray and velocity.dtype is _FLOAT32
              and velocity.shape == (3,)):
            self._one_velocity[0] = velocity if self.velocity else np.nan
        else:
            return self._step_checked(values, velocity)
        return self._run_one()

    def _altitude_error(self) -> ValueError:
        if self.reads_altitude:
            return ValueError(f"{self.path or 'this controller'} is a {self.metadata.contract} file: pass the "
                              "altimeter's range as altitude (NaN if invalid; it then never pitches down)")
        return ValueError(f"{self.path or 'this controller'} is a {CONTRACT_V1} file, which has no altitude "
                          "input; call it without altitude")

    def _step_checked(self, values: tuple, velocity=None) -> np.ndarray:
        """``step`` for anything but one vehicle's float32 arrays without a velocity: each input checked, with its
        name."""
        if velocity is not None and not self.has_velocity:
            raise ValueError(f"{self.path or 'this controller'} is a {self.metadata.contract} file, which has no "
                             f"velocity input (a {CONTRACT_V4} or later file has); call it without velocity")
        values = tuple(map(np.asarray, values))
        sonar = values[0]
        if sonar.ndim == 1:  # one vehicle, as other arrays or numbers: checked, with its name, and copied in
            for (name, width), value in zip(self.inputs, values, strict=True):
                _check_one(name, width, value)
            for view, value in zip(self._one_in, values, strict=True):
                view[...] = value.reshape(-1)
            if self.has_velocity:
                self._one_velocity[...] = np.nan
                if velocity is not None:
                    velocity = np.asarray(velocity)
                    _check_one("velocity", 3, velocity)
                    if self.velocity:  # flown without its velocity input: unknown, whatever is given
                        self._one_velocity[0] = velocity
            return self._run_one()
        if sonar.ndim != 2:
            raise ValueError(f"sonar must have shape (5,) for one vehicle or (N, 5) for a batch, got {sonar.shape}")
        feeds = {}
        for (name, width), value in zip(self.inputs, values, strict=True):
            value = np.asarray(value)
            if value.shape != (len(sonar), width):
                raise ValueError(f"{name} must have shape ({len(sonar)}, {width}) for a batch of {len(sonar)}, "
                                 f"got {value.shape}")
            _check_dtype(name, value)
            feeds[name] = np.ascontiguousarray(value, dtype=np.float32)
        if not self.stateful:
            return self.session.run(self._out, feeds, self._run_options)[0]
        feeds["state"] = self._state_for(len(sonar))
        if self.has_velocity:
            if velocity is not None:
                velocity = np.asarray(velocity)
                if velocity.shape != (len(sonar), 3):
                    raise ValueError(f"velocity must have shape ({len(sonar)}, 3) for a batch of {len(sonar)}, got "
                                     f"{velocity.shape}")
                _check_dtype("velocity", velocity)
            if velocity is None or not self.velocity:  # none, or flown without its velocity input: unknown
                feeds["velocity"] = np.full((len(sonar), 3), np.nan, np.float32)
            else:
                feeds["velocity"] = np.ascontiguousarray(velocity, dtype=np.float32)
        command, self.state = self.session.run(self._out, feeds, self._run_options)
        return command

    def _run_one(self) -> np.ndarray:
        """Run the graph on the bound row; a copy of the command, so the caller's array outlives the next call."""
        if self.stateful:
            state = self._state_for(1)
            if state is not self._one_state:  # a new mission, or a state set from outside: into the bound row
                self._one_state[...] = state
                self.state = self._one_state
            self._run_bound()
            self._one_state[...] = self._one_state_out
            return self._one_command.copy()
        self._run_bound()
        return self._one_command.copy()


_FLOAT32 = np.dtype(np.float32)


#: the shapes one vehicle's input may have: (width,), and () for a single number
_ONE_SHAPES = {w: ((w,), ()) if w == 1 else ((w,),) for inputs in INPUTS.values() for _, w in inputs}


def _bound_runner(session, binding, options):
    """A call that runs ``session`` on ``binding`` with the run ``options`` made once (without them onnxruntime
    makes a default set on every call, about 2.5 us of a 25 us one). The public ``run_with_iobinding`` also
    checks, in Python, for a WebGPU graph capture, which a CPU session never makes: where onnxruntime exposes
    the compiled session and binding it wraps (``_sess``, ``_iobinding``) and the session captures no graph,
    the call goes to them directly."""
    compiled, bound = getattr(session, "_sess", None), getattr(binding, "_iobinding", None)
    run = getattr(compiled, "run_with_iobinding", None)
    capturing = getattr(compiled, "is_webgpu_graph_capture_enabled", None)
    if run is None or bound is None or (capturing is not None and capturing()):
        return lambda: session.run_with_iobinding(binding, options)
    return lambda: run(bound, options)


def _check_one(name: str, width: int, value: np.ndarray) -> None:
    if value.shape not in _ONE_SHAPES[width]:
        raise ValueError(f"{name} must have shape ({width},) for one vehicle, got {value.shape}")
    _check_dtype(name, value)


def _check_dtype(name: str, value: np.ndarray) -> None:
    if value.dtype.kind not in "fiu":
        raise ValueError(f"{name} must hold real numbers (float32 preferred), got dtype {value.dtype}")


def _check_io(session, path, inputs, outputs) -> None:
    got_in = [(i.name, i.type, i.shape) for i in session.get_inputs()]
    want = [name for name, _ in inputs]
    if [g[0] for g in got_in] != want:
        raise ContractError(f"{path}: inputs are {[g[0] for g in got_in]}, expected {want}")
    for (name, typ, shape), (_, width) in zip(got_in, inputs, strict=True):
        if typ != "tensor(float)" or len(shape) != 2 or shape[1] != width:
            raise ContractError(f"{path}: input {name} is {typ} {shape}, expected float32 [N, {width}]")
    outs = session.get_outputs()
    if [(o.name, o.shape[1:]) for o in outs] != [(name, [width]) for name, width in outputs]:
        raise ContractError(f"{path}: outputs must be {', '.join(f'float32 {n!r} [N, {w}]' for n, w in outputs)}, "
                            f"got {[(o.name, o.shape) for o in outs]}")
