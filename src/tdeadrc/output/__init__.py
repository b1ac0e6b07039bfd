"""Writing results: atomic files (``files``), Markdown tables and report parts
(``tables``) and figures of time responses (``figures``).  A leaf: imports nothing else of
tdeadrc, and every other subpackage may use it.
"""
