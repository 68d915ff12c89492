"""The shipped scenario plug-ins: every public module here registers one scenario kind.

:func:`rapq_verify.kinds.kinds` imports each module of this package (names not starting
with ``_``) on its first look-up; a module calls :func:`rapq_verify.kinds.register_kind`
with its :class:`~rapq_verify.kinds.ScenarioKind`. Modules starting with ``_`` are the
plug-ins' helpers (report figures, recording parts), imported only when used.
"""

#: The plug-ins imported first (in this order: the paper's two examples), then the others by name.
FIRST = ("highway", "overtaking")
