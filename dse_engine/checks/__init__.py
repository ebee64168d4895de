"""What a design proves, computed from the gains alone: verification, certificates, performance,
the paper's assumptions."""
