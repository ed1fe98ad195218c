# No logger (Lightning's logger=False).
{}
