"""The line-following task: ``LineFollowEnv`` (``mahowald/LineFollow-v0``), its world and controllers."""
