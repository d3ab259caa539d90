"""The scripts users run (``python train/<script>.py ...``); a package only so that tests can import them."""
