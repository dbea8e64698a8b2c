"""Modelling the cloud (thesis 12, 8.2): planes, outlines, vegetation, profiles.

- :mod:`.resolution`: local horizontal / vertical resolution (eq. 8.18 measured on the cloud);
- :mod:`.normals`: local normals and shape on a voxel grid;
- :mod:`.ransac`: sequential weighted adaptive RANSAC with connectivity (12.1.2.1);
- :mod:`.plane_fit`: weighted barycentre and normal (eq. 12.1-12.2) with an honest covariance;
- :mod:`.contour`: Delaunay outlines, alpha shape, simplification (12.1.2.2);
- :mod:`.vegetation`: foliage from the zero points by region growing (8.2.3, 12);
- :mod:`.profiles`: fixed-interval profiles from the column ids (8.2.4);
- :mod:`.street`: the whole model of a cloud (:func:`model_cloud`).
"""
