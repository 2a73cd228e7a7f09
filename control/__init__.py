"""trackplan's simulator: unicycle model, the paper's bounded tracking controller, replay."""
