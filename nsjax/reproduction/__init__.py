"""The thesis's tables, reproduced: the experiments (``experiments``), their run directories
(``jobs``), training them on this machine's cores (``schedule``), and the report with the doc
blocks it fills (``report``, ``docblocks``). The CLI is ``nsjax.cli.reproduce``."""
