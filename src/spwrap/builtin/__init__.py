"""The plugins spwrap ships: they register through the same hooks a third-party package uses."""
