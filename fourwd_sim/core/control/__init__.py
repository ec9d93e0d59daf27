"""Chapter 3: the linear reference model, the tracking controller, the side-slip observer."""
