"""The built-in components, named by import string so the harness imports none of them.

Each row: ``(kind, name, target, description, is_prefix_family)``. Add a
built-in here; third-party packages use the ``sctest.arbiters`` /
``sctest.users`` entry-point groups instead.
"""

from __future__ import annotations

#: Built-in users a person drives: one episode at a time, in this process (``registry.interactive``).
INTERACTIVE_USERS = frozenset({"joystick"})

BUILTINS: list[tuple[str, str, str, str, bool]] = [
    (
        "user",
        "planner",
        "style_models.planner:PlannerUser",
        "follows the global plan smoothly (the paper's no-style baseline)",
        False,
    ),
    (
        "user",
        "synthetic",
        "style_models.synthetic:make_synthetic",
        "synthetic:<style>[+<style>] (none sinusoid tremor drift spastic slow laggy noisy) "
        "or synthetic:person=<name>",
        True,
    ),
    (
        "user",
        "lord",
        "style_models.lord.user:make_lord",
        "lord:<person> (a trained person of the LORD model) or lord:demos=PATH (a new person, K demos)",
        True,
    ),
    (
        "user",
        "lord-paper",
        "style_models.lord.user:make_lord_paper",
        "lord-paper:<person>: the paper's form (reconstructed next pose -> command), for comparison",
        True,
    ),
    (
        "user",
        "joystick",
        "style_models.joystick:make_joystick",
        "joystick:<device>: a person at a real stick (Linux joystick API, e.g. joystick:/dev/input/js0), "
        "with --gui",
        True,
    ),
    (
        "arbiter",
        "passthrough",
        "controllers.passthrough:PassThrough",
        "the user alone: the baseline of every comparison",
        False,
    ),
    (
        "arbiter",
        "blend",
        "controllers.blend:Blend",
        "linear blending with a plan-following robot; alpha fixed or from clearance and TTC",
        False,
    ),
    (
        "arbiter",
        "cbf_qp",
        "controllers.cbf_qp:CbfQp",
        "control-barrier-function safety filter on the user's command (OSQP)",
        False,
    ),
    (
        "arbiter",
        "mpc",
        "controllers.mpc:Mpc",
        "minimal-intervention nonlinear MPC in casadi (fatrop or ipopt)",
        False,
    ),
    (
        "arbiter",
        "mpc_qp",
        "controllers.mpc_qp:MpcQp",
        "minimal-intervention MPC linearised each step, one QP (OSQP)",
        False,
    ),
]
