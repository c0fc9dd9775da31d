"""Every error and warning t2r-plugin raises on purpose, in one module (light: stdlib only).

Catch :class:`T2RError` for all of them, or one kind::

    T2RError
    ├── InvalidInputError (ValueError)       bad or missing input: data, info, config, prompt
    │   └── UnsafeFileError (UnpicklingError)  a file that would run code when loaded
    ├── StackMismatchError (ImportError)     the OpenMMLab stack is missing or mismatched
    └── FrozenWeightsMismatchError (RuntimeError)  a slim checkpoint's frozen weights differ

    EvaluationWarning (UserWarning)          input evaluated with a documented fallback

Each also derives from the built-in exception it refines, so code catching ``ValueError``,
``ImportError`` or ``RuntimeError`` keeps working. Messages name the file (and line) and the
problem.
"""

import pickle


class T2RError(Exception):
    """Base of every error t2r-plugin raises on purpose."""


class InvalidInputError(T2RError, ValueError):
    """Bad or missing input; the message names the file (and line) and the problem.

    Raised for data files (points, labels, calibration, prompts), info files, configs,
    checkpoints and command-line arguments, whichever dataset they belong to.
    """


class UnsafeFileError(InvalidInputError, pickle.UnpicklingError):
    """An info pickle names a global outside the allowlist (it would run code)."""


class InfoLimitError(InvalidInputError, pickle.UnpicklingError):
    """An info file holds what info files never hold, or more than a size limit allows.

    E.g. object arrays or BUILD state on a global; too many objects, nesting levels, array
    elements or bytes.
    """


class StackMismatchError(T2RError, ImportError):
    """The OpenMMLab stack t2r-plugin needs is missing or has the wrong version."""


class FrozenWeightsMismatchError(T2RError, RuntimeError):
    """A slim checkpoint was saved with other frozen weights than the ones rebuilt here."""


class EvaluationWarning(UserWarning):
    """Input that is evaluated with a documented fallback.

    Missing prediction files, unknown class names, degenerate predicted boxes.
    """


#: What to use instead of ``mmdet3d.apis.inference_detector``, which passes neither a prompt
#: nor the point width of the sensor (named by the errors of that route).
INFERENCE_HINT = (
    'mmdet3d.apis.inference_detector passes no prompt (and no point width); use '
    't2r_plugin.apis.Talk2RadarInferencer(config, checkpoint)(points, prompts) or '
    '`t2r infer CONFIG CHECKPOINT --points FILE --prompt TEXT`'
)


class Interrupted(KeyboardInterrupt):
    """A run stopped by SIGINT, SIGTERM or SIGHUP (by :func:`t2r_plugin.interruption.stop`).

    Being a KeyboardInterrupt, it unwinds like Ctrl-C: every ``except BaseException`` /
    ``finally`` cleanup (temporary files and folders of the atomic writers) runs, and the
    command line prints one ``interrupted`` line.
    """

    def __init__(self, signum: int) -> None:
        import signal

        self.signum = signum
        self.signame = signal.Signals(signum).name
        super().__init__(self.signame)
