"""From a derivation to files: the OCP as stage-wise CasADi functions (ocp), the generated C
controller (codegen, interface), design.json and report.md (report), written atomically
(outdir).  Imports only ``derive``."""
