"""Command-line commands beyond the core ones of :mod:`contiplan.cli`, one module per area.

Each module defines click commands that :data:`contiplan.cli.LAZY_COMMANDS` names; the group
imports a module only when one of its commands is used.
"""
