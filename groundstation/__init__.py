"""The ground station: records, replays and analyses missions, and launches them."""
