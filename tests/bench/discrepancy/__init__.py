"""Concealed-effect generator for the model-discrepancy benchmark.

Physical truth models that the 2DOF model of the paper leaves out, case drawing, and the
benchmark entry point ``bench_diagnose.py``. Everything here simulates a *truth*; nothing
here diagnoses. Only ``bench_diagnose.py`` imports ``service.diagnose``, through its public
``diagnose_recording`` and never with the truth, so the generator cannot leak into the
diagnoser nor the diagnoser into the generator.

Modules:
    vehicles   linear state-space vehicles (rigid 2DOF, car-body bending mode, Maxwell
               damper) and the fixed-step RK4 integrator for nonlinear force laws
    effects    one modifier per effect on a ``TruthModel``; ``simulate_truth`` runs it
    cases      random case drawing (effect, strength, vehicle, speed, noise, timing)
    realise    a case's truth run, its true zeta2 and Delta Id (eq. 17 with vs without)
    scoring    confusion matrix and the Done-when statistics
"""
