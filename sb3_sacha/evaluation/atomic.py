"""The safe output writers, :mod:`sb3_sacha.common.atomic`, under the name the evaluation tools import them by."""

from sb3_sacha.common.atomic import OutputError, atomic_dir, atomic_file, check_writable, keep_in_temp

__all__ = ["OutputError", "atomic_dir", "atomic_file", "check_writable", "keep_in_temp"]
