"""Scans a user has (ScanNet, Matterport3D, HM3D, Replica): readers, the category maps, the
leak of an incomplete scan and closing it. Entry point: :func:`importer.import_scan`."""
