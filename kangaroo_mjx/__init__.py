"""kangaroo_mjx."""
