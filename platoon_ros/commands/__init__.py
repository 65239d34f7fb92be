"""Subcommands of the ``platoon`` CLI, one module each (see ``platoon_ros.cli``)."""
