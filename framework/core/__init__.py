"""The contract and the data model: the ``Backend`` stage interface and its capabilities, the
scene, configuration, geometry, outputs, TREE index, clocks, errors and the backend registry.
Imports nothing from the layers above."""
