"""An independent multibody benchmark of published passenger cars.

A time-domain vertical model of a whole car (body bounce, pitch and first bending, two
bogies with bounce and pitch, four wheelsets on one track profile) written without any code
of the monitor's own simulator or physics, encoded into candump logs through the project's
DBC, replayed through ``python -m service replay`` and scored against the truth.
"""
