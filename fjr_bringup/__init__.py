"""fjr_bringup: the ``fjr`` command line and process management (``fjr run``)."""
