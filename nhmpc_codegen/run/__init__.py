"""The compiled controller at work: its cffi handle (controller), closed loops and nhmpc-sim
(sim), their figures (plots).  Imports ``emit`` and ``derive``."""
