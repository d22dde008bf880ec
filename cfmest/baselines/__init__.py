"""Other ways to distribute the total ground wrench between the feet, for comparison with the DDCS."""
