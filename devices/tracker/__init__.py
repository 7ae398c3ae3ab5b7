"""The laser tracker agent (Leica LTD800 6DOF or FARO ION 3DOF): continuous measurement."""
