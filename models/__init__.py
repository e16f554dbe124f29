"""The MJCF models as package data: installed as ``agvsim.models`` (see ``agvsim.constants``)."""
