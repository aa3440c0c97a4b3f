"""The 3D view of a job: its stored scene, built into viser, served per job behind the app."""
