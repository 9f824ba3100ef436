"""Result output: the netCDF-4 result set (:mod:`solver.export.netcdf`) and ParaView
series (:mod:`solver.export.vtk`)."""
