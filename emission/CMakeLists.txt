# photocharge::emission — triangular-energy photoemission, curves, equilibria, linearisation.
# Links only the plain data types of geometry (no assimp, no CGAL).
photocharge_module(emission SOURCES src/escape.cpp src/model.cpp src/switching.cpp PUBLIC_LINKS photocharge::model)
