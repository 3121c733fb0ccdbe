# photocharge::model — plain data types (sensor model, absorption table); Eigen and photocharge::common only.
photocharge_module(model SOURCES src/sensor_model.cpp PUBLIC_LINKS Eigen3::Eigen photocharge::common)
# photocharge::geometry — GRS generator, mesh I/O (assimp), mesh checks and pairing (CGAL).
photocharge_module(geometry
  SOURCES src/grs.cpp src/mesh_io.cpp src/ply_reader.cpp src/analysis_cgal.cpp
  PUBLIC_LINKS photocharge::model
  PRIVATE_LINKS assimp::assimp CGAL::CGAL TBB::tbb)
