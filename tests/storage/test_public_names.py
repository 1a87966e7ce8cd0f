import app.storage
import workers


def test_storage_exports_exactly_its_public_names():
    assert sorted(app.storage.__all__) == sorted(
        "FINAL_STATUSES PLAN_STATUSES ApiKey Base CachedController ClaimedPlan Database DatabaseControllerCache "
        "DatabaseSink Lease LeaseLost LlmCall Plan PlanAttempt PlanEvent ReapReport announce cancels_requested claim_next "
        "create_database_engine current_revision finish_plan head_revision jsonable new_id "
        "reap_expired_leases release_leases_of_gone_owners record_attempt release_plan renew_lease request_cancel upgrade utcnow".split()
    )
    assert all(getattr(app.storage, name) is not None for name in app.storage.__all__)


def test_workers_exports_exactly_its_public_names():
    assert sorted(workers.__all__) == sorted(
        "PlanRunner Worker default_worker_id".split()
    )
    assert all(getattr(workers, name) is not None for name in workers.__all__)
