"""The schema exists only through migrations: autogenerate finds nothing to add, and
upgrade / downgrade / upgrade work on every backend. A trial may offer 2 or 3 stimuli
(A/B, A/B/C)."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from sqlalchemy import inspect, select

import app.models  # noqa: F401
from app.config import Settings
from app.db import Base, make_engine, make_sessionmaker
from app.migrate import current_revision, downgrade, head_revision, upgrade
from app.models import Arrival, Choice, Experiment, Participant, Trial, TrialStimulus


def test_models_match_migrations(settings: Settings) -> None:
    engine = make_engine(settings)
    with engine.connect() as conn:
        diff = compare_metadata(
            MigrationContext.configure(conn, opts={"compare_type": True}), Base.metadata
        )
    engine.dispose()
    assert diff == []


def test_upgrade_downgrade_upgrade(settings: Settings) -> None:
    engine = make_engine(settings)
    assert current_revision(engine) == head_revision()
    downgrade(engine, "base")
    tables = set(inspect(engine).get_table_names()) - {"alembic_version"}
    assert tables == set()
    upgrade(engine)
    assert current_revision(engine) == head_revision()
    assert set(Base.metadata.tables) <= set(inspect(engine).get_table_names())
    engine.dispose()


def test_ab_trial_offers_two_stimuli_at_head(settings: Settings, make_stimulus_set) -> None:  # noqa: ANN001
    set_id = make_stimulus_set(n_levels=3)
    engine = make_engine(settings)
    factory = make_sessionmaker(engine)
    with factory() as session:
        from app.models import Stimulus

        stimuli = list(session.scalars(select(Stimulus).where(Stimulus.set_id == set_id)))
        exp = Experiment(slug="ab-test", title="A/B", design="ab")
        session.add(exp)
        session.flush()
        participant = Participant(token="t" * 32, experiment_id=exp.id, experiment_version=1)
        session.add(participant)
        session.flush()
        trial = Trial(participant_id=participant.id, index=0, design="ab")
        session.add(trial)
        session.flush()
        for pos, stim in enumerate(stimuli[:2]):
            session.add(
                TrialStimulus(trial_id=trial.id, position=pos, stimulus_id=stim.id, label="AB"[pos])
            )
        session.add(
            Choice(
                trial_id=trial.id,
                participant_id=participant.id,
                stimulus_id=stimuli[1].id,
                level=stimuli[1].level,
                position=1,
                shown_label="B",
                client_choice_id="c1",
            )
        )
        session.commit()
        offered = session.scalars(
            select(TrialStimulus).where(TrialStimulus.trial_id == trial.id)
        ).all()
        assert [o.label for o in offered] == ["A", "B"]
    engine.dispose()


def test_upgrade_from_first_revision_keeps_data(settings: Settings, make_stimulus_set) -> None:  # noqa: ANN001
    """Data written at the first revision survives every later migration."""
    from alembic.script import ScriptDirectory
    from sqlalchemy import text

    from app.migrate import alembic_config

    set_id = make_stimulus_set(n_levels=3)
    revisions = list(ScriptDirectory.from_config(alembic_config()).walk_revisions())
    first = revisions[-1].revision
    engine = make_engine(settings)
    with engine.begin() as conn:
        stimuli = conn.execute(
            text("SELECT id, level FROM stimuli WHERE set_id = :s ORDER BY level"), {"s": set_id}
        ).all()
        manifest = conn.execute(
            text("SELECT manifest FROM stimulus_sets WHERE id = :s"), {"s": set_id}
        ).scalar_one()
    # Go back to the first revision (the set's rows must survive the downgrade too, since every
    # later migration is additive), write a participant with a trial and a choice in its schema,
    # then upgrade to the head.
    downgrade(engine, first)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT count(*) FROM stimuli")).scalar_one() == len(stimuli)
        conn.execute(
            text(
                "INSERT INTO experiments (id, slug, title, design, status, display_order,"
                " label_base,"
                " assignment_timeout_min, completion_code, redirect_url, exclude_experiments,"
                " exclusion_rules, consent_text, instructions_text, current_version, created_at)"
                " VALUES (1, 'kept', 'Kept', 'pick_one', 'open', 'increasing', 0, 30, 'C', '',"
                " '[]', '{}', 'c', 'i', 1, CURRENT_TIMESTAMP)"
            )
        )
        conn.execute(
            text(
                "INSERT INTO participants (id, token, experiment_id, experiment_version, status,"
                " is_preview, user_agent, client_info, arrived_at, browser_key)"
                " VALUES (1, 'tok-kept-000000000000000', 1, 1, 'completed', false, 'ua', '{}',"
                " CURRENT_TIMESTAMP, 'browser-kept')"
            )
        )
        conn.execute(
            text(
                'INSERT INTO trials (id, participant_id, "index", design, created_at)'
                " VALUES (1, 1, 0, 'pick_one', CURRENT_TIMESTAMP)"
            )
        )
        for pos, (stim_id, level) in enumerate(stimuli):
            conn.execute(
                text(
                    "INSERT INTO trial_stimuli (trial_id, position, stimulus_id, label)"
                    " VALUES (1, :p, :s, :l)"
                ),
                {"p": pos, "s": stim_id, "l": str(level)},
            )
        conn.execute(
            text(
                "INSERT INTO choices (trial_id, participant_id, stimulus_id, level, position,"
                " shown_label, comment, client_choice_id, chosen_at)"
                " VALUES (1, 1, :s, 2, 2, '2', 'kept comment', 'c-kept', CURRENT_TIMESTAMP)"
            ),
            {"s": stimuli[2][0]},
        )
    upgrade(engine)
    assert current_revision(engine) == head_revision()
    with make_sessionmaker(engine)() as session:
        choice = session.scalars(select(Choice)).one()
        assert (choice.level, choice.comment) == (2, "kept comment")
        participant = session.scalars(select(Participant)).one()
        assert participant.token == "tok-kept-000000000000000"
        # The participant's arrival is backfilled, so the funnel counts them as arrived.
        arrival = session.scalars(select(Arrival)).one()
        assert (arrival.experiment_id, arrival.browser_key) == (1, "browser-kept")
        assert arrival.arrived_at == participant.arrived_at
        assert len(session.scalars(select(TrialStimulus)).all()) == len(stimuli)
    with engine.begin() as conn:
        assert (
            conn.execute(
                text("SELECT manifest FROM stimulus_sets WHERE id = :s"), {"s": set_id}
            ).scalar_one()
            == manifest
        )
    engine.dispose()


def test_prolific_ids_that_differ_only_by_case_are_one_person_after_0006(
    settings: Settings,
) -> None:
    """0006 keeps every row: the earliest keeps its PID, a later case-duplicate keeps its data
    with the PID moved into client_info; afterwards the index refuses another case variant."""
    import pytest
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError

    engine = make_engine(settings)
    downgrade(engine, "0005")
    with engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO experiments (id, slug, title, design, status, display_order, label_base,"
            " assignment_timeout_min, completion_code, redirect_url, exclude_experiments,"
            " exclusion_rules, consent_text, instructions_text, current_version, created_at)"
            " VALUES (7, 'case', 'Case', 'pick_one', 'open', 'increasing', 0, 30, 'C', '',"
            " '[]', '{}', 'c', 'i', 1, CURRENT_TIMESTAMP)"))
        for pid_id, pid in ((11, "AbC123"), (12, "abc123"), (13, "zz9")):
            conn.execute(text(
                "INSERT INTO participants (id, token, experiment_id, experiment_version, status,"
                " is_preview, user_agent, client_info, arrived_at, prolific_pid)"
                " VALUES (:i, :t, 7, 1, 'assigned', false, 'ua', '{}', CURRENT_TIMESTAMP, :p)"),
                {"i": pid_id, "t": f"token-case-{pid_id:020d}", "p": pid})
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        rows = {p.id: p for p in session.scalars(select(Participant).where(
            Participant.experiment_id == 7))}  # fmt: skip
        assert rows[11].prolific_pid == "AbC123" and rows[13].prolific_pid == "zz9"
        assert rows[12].prolific_pid is None
        assert rows[12].client_info["prolific_pid_case_duplicate"] == {
            "prolific_pid": "abc123", "of_participant": 11}
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(text(
            "INSERT INTO participants (id, token, experiment_id, experiment_version, status,"
            " is_preview, user_agent, client_info, arrived_at, prolific_pid)"
            " VALUES (14, 'token-case-14', 7, 1, 'assigned', false, 'ua', '{}',"
            " CURRENT_TIMESTAMP, 'ABC123')"))
    # The downgrade gives the moved ID back.
    downgrade(engine, "0005")
    with engine.begin() as conn:
        assert conn.execute(text("SELECT prolific_pid FROM participants WHERE id = 12")
                            ).scalar_one() == "abc123"  # fmt: skip
    upgrade(engine)
    engine.dispose()
