"""Loading the training stack for the subcommands that need a model (``infer``, ``demo``)."""


def load_stack() -> None:
    """Check the OpenMMLab stack and register the plugin.

    Raises:
        t2r_plugin.errors.StackMismatchError: naming the missing or mismatched package, before
            any of them is imported half-way by mmdet3d itself.
    """
    import t2r_plugin.registration  # noqa: F401  (compat.apply_all() checks the stack first)
