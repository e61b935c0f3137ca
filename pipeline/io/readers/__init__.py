"""One reader module per raw log format behind one interface (:mod:`pipeline.io.logs`)."""
