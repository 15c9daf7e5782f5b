"""What the four algorithms share."""
