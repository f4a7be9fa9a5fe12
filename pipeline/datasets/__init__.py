"""Reading and checking written datasets (:mod:`.validate`: ``poseforge validate``)."""
