"""The command lines: ``train`` (``train.py``) and ``evaluate`` (``eval.py``). They parse flags,
print and map errors to exit codes; the library below them does not print."""
