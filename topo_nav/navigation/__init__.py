"""Navigation: the robot protocol, the planner, perception and the route follower."""

from .._exports import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(
    __name__,
    {
        ".robot": ("Observation", "Robot"),
        ".planner": ("NoRoute", "Planner", "PlannerConfig", "Route", "plan_route"),
        ".perception": ("Perception", "VisionPerception"),
        ".follow": ("FollowConfig", "FollowResult", "RouteFollower"),
    },
)
