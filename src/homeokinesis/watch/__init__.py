"""Watching a run: the live stream (Rerun), videos and the clips they show.

- :mod:`.live`: a run streamed to Rerun as it goes, or replayed from its logs;
- :mod:`.video`: a video rendered from the logged states;
- :mod:`.gym_video`: the same for a MuJoCo-based Gymnasium environment, by its renderer;
- :mod:`.clips`: which moments a video shows and how its file is written.
"""
